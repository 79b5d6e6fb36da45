"""Model-agnostic interfaces of the differentiable humans the search composes.

Conventions shared by every backend (so the search never looks inside a model):

- World frame: z up, metres, ground plane z = 0. A body in its canonical orientation
  (``global_orient`` = identity) stands upright facing -y, its right side at -x.
- Rotations are axis-angle vectors (radians) in the backend's own joint frames; the pose
  priors are trained per backend, so only shapes and names must agree.
- ``transl`` of a body is the world position of its root (pelvis) joint; ``global_orient``
  rotates the body about that joint.
- A hand's ``global_orient``/``transl`` place the hand model's wrist frame in the world;
  ``BodyModel.right_wrist_frame`` returns the same quantities for a posed body, so that a
  hand posed with them coincides with the body's right hand.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import torch

from flexgrasp.errors import ConfigError
from flexgrasp.models.inner_spheres import InnerSpheres, inner_spheres
from flexgrasp.models.joint_limits import JointLimits


@dataclass
class ModelOutput:
    """Posed model.

    vertices: (B, V, 3) metres, world frame (V = len(vertex_ids) on the fast path).
    joints: (B, J, 3) world joint positions.
    joint_frames: (B, J, 3, 3) world orientation of each joint frame, or None.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    joint_frames: torch.Tensor | None = None


@dataclass
class Rig:
    """A body's skeleton and skin, for rigged exports: linear blend skinning, exactly as the
    model poses its vertices (v = sum_j w_vj W_j B_j^-1 r_v, W_j a posed joint frame).

    names: (J,) joint names, the order of ``ModelOutput.joints``; parents: (J,) parent index,
    -1 for the root; bind: (J, 4, 4) rest frame B_j of each joint (model frame, metres);
    skin_weights: (V, J), rows summing to one; rest_vertices: (V, 3) r_v.
    """

    names: list[str]
    parents: list[int]
    bind: np.ndarray
    skin_weights: np.ndarray
    rest_vertices: np.ndarray


@dataclass
class SubsampledMesh:
    """A coarse version of the body mesh for the connectivity loss.

    vertex_ids: (S,) indices into the full body mesh (the coarse vertices are body vertices).
    faces: (F, 3) triangles over the S coarse vertices.
    edges: (E, 2) unique undirected vertex adjacency, i < j.
    """

    vertex_ids: np.ndarray
    faces: np.ndarray
    edges: np.ndarray


@dataclass
class BodyVertexSets:
    """Named vertex sets of a body mesh that the search and the metrics need.

    right_hand: (H,) body vertex ids of the right hand; ``right_hand[i]`` corresponds to
        vertex ``hand_vertex_ids[i]`` of the paired hand model.
    hand_vertex_ids: (H,) hand-model vertex ids matching ``right_hand``.
    wrist: (W,) positions *within* ``right_hand`` of the wrist-region vertices
        (weighted x3 in hand matching).
    head_back, head_front: body vertex ids of the back and front of the head (gaze).
    soles: body vertex ids of the foot soles.
    subsampled: coarse mesh for the connectivity loss.
    """

    right_hand: np.ndarray
    hand_vertex_ids: np.ndarray
    wrist: np.ndarray
    head_back: int
    head_front: int
    soles: np.ndarray
    subsampled: SubsampledMesh


#: body segments, in the order of :attr:`Skeleton.segment_of_vertex`'s values; the head
#: includes the neck (de Leva's segment)
SEGMENTS = (
    "head",
    "trunk",
    "upperarm.L",
    "upperarm.R",
    "forearm.L",
    "forearm.R",
    "hand.L",
    "hand.R",
    "thigh.L",
    "thigh.R",
    "shank.L",
    "shank.R",
    "foot.L",
    "foot.R",
)
#: the named joints every backend provides (``.L`` / ``.R`` for the sided ones)
SKELETON_JOINTS = ("pelvis", "lumbar", "neck", "head") + tuple(
    f"{j}.{s}" for j in ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle") for s in "LR"
)


@dataclass
class Skeleton:
    """What the posture measures read of a body model, the same names for every backend.

    joints: name of :data:`SKELETON_JOINTS` -> index into ``ModelOutput.joints`` (``hand`` is
        the middle finger's knuckle, ``lumbar`` the lowest spine joint above the pelvis);
    segment_of_vertex: (V,) index into :data:`SEGMENTS` of each body vertex (its dominant
        skinning joint's segment);
    heels: "L" / "R" -> body vertex ids of the back of each sole (a foot whose heel is off
        the floor while its toes touch stands on its toes).
    """

    joints: dict[str, int]
    segment_of_vertex: np.ndarray
    heels: dict[str, np.ndarray]


class MeshModel(ABC, torch.nn.Module):
    """What bodies and hands share: a triangle mesh with a fixed topology and, where the
    model ships them, anatomical joint limits (anny; None for SMPL-X and MANO: the code that
    needs them asks through :func:`joint_limits_of`, which says so)."""

    limits: JointLimits | None = None

    @property
    @abstractmethod
    def faces(self) -> np.ndarray:
        """(F, 3) int64 triangles of the full mesh."""

    @property
    @abstractmethod
    def num_vertices(self) -> int: ...


class HandModel(MeshModel):
    """A differentiable right hand: finger pose + wrist frame -> vertices (B, Vh, 3).
    ``limits`` covers the finger joints."""

    #: names of the finger joints, in the order of ``hand_pose``'s second axis
    joint_names: list[str]

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @abstractmethod
    def forward(
        self,
        hand_pose: torch.Tensor,
        global_orient: torch.Tensor,
        transl: torch.Tensor,
        vertex_ids: torch.Tensor | None = None,
    ) -> ModelOutput:
        """Pose the hand.

        hand_pose: (B, Jh, 3) axis-angle per finger joint (radians), or (B, Jh, 3, 3).
        global_orient: (B, 3) axis-angle or (B, 3, 3) rotation of the wrist frame in the world.
        transl: (B, 3) world position of the wrist joint (metres).
        vertex_ids: optional (K,) subset of vertices to evaluate (fast path).
        """

    def template_wrist(self) -> torch.Tensor:
        """(3,) metres: the wrist joint of the unposed template in the frame of the model's
        own layer. A prior trained on that layer's raw translation (GrabNet on MANO's
        ``transl``) adds it to reach this interface's wrist position; zero by default."""
        return torch.zeros(3)


class BodyModel(MeshModel):
    """A differentiable full body with a fixed shape: pose -> vertices (B, V, 3).
    ``limits`` covers the body joints (the pose prior's domain)."""

    #: names of every joint of ``ModelOutput.joints``, in its order
    joint_names: list[str]
    #: names of the body joints driven by ``body_pose`` (the pose prior's domain)
    body_joint_names: list[str]
    #: names of the right-hand finger joints driven by ``right_hand_pose``
    hand_joint_names: list[str]
    #: names of the ``body_pose`` joints from the right collarbone to the right wrist (what
    #: moves the right hand and nothing below the chest)
    right_arm_joint_names: list[str]
    #: names of the ``body_pose`` joints from the neck's base to the head (what turns the head
    #: and nothing else)
    neck_joint_names: list[str]

    @property
    def right_arm_joints(self) -> list[int]:
        """Indices into ``body_pose``'s second axis of :attr:`right_arm_joint_names`."""
        return [self.body_joint_names.index(n) for n in self.right_arm_joint_names]

    @property
    def neck_joints(self) -> list[int]:
        """Indices into ``body_pose``'s second axis of :attr:`neck_joint_names`."""
        return [self.body_joint_names.index(n) for n in self.neck_joint_names]

    @property
    def num_body_joints(self) -> int:
        return len(self.body_joint_names)

    def _cached(self, name: str, compute):
        # in __dict__, not as a module attribute: nn.Module would try to register it
        if name not in self.__dict__:
            self.__dict__[name] = compute()
        return self.__dict__[name]

    @property
    def vertex_sets(self) -> BodyVertexSets:
        """Named vertex sets, computed once from the template and cached."""
        return self._cached("_vertex_sets_cache", self._compute_vertex_sets)

    @abstractmethod
    def _compute_vertex_sets(self) -> BodyVertexSets: ...

    @property
    def skeleton(self) -> Skeleton:
        """Named joints, segments and heels (:class:`Skeleton`), computed once and cached."""
        return self._cached("_skeleton_cache", self._compute_skeleton)

    @abstractmethod
    def _compute_skeleton(self) -> Skeleton: ...

    @property
    def inner_spheres(self) -> InnerSpheres:
        """Spheres inside the rest body that follow its vertices
        (:mod:`flexgrasp.models.inner_spheres`), computed once (~1.5 s) and cached."""
        return self._cached("_inner_spheres_cache", self._compute_inner_spheres)

    def _compute_inner_spheres(self) -> InnerSpheres:
        with torch.no_grad():
            rest = self(torch.zeros(1, self.num_body_joints, 3)).vertices[0].cpu().numpy()
        return inner_spheres(rest, self.faces, self.skeleton.segment_of_vertex)

    @abstractmethod
    def forward(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
        right_hand_pose: torch.Tensor | None = None,
        vertex_ids: torch.Tensor | None = None,
        left_hand_pose: torch.Tensor | None = None,
    ) -> ModelOutput:
        """Pose the body.

        body_pose: (B, Jb, 3) axis-angle per body joint (radians).
        global_orient: (B, 3) axis-angle or (B, 3, 3); identity when None.
        transl: (B, 3) world root position (metres); zero when None.
        right_hand_pose: (B, Jh, 3) finger pose (or (B, Jh, 3, 3)), shared 1:1 with the paired
            hand model.
        left_hand_pose: the same for the left hand, in the mirror-image joints
            (``models/mirror.py``: a right pose p mirrors to (p_x, -p_y, -p_z)); rest when None.
        vertex_ids: optional (K,) subset of vertices to evaluate; the shape is baked once,
            so this costs kinematics plus skinning of K vertices only.
        """

    def mirror_frames(self, names: list[str]) -> torch.Tensor | None:
        """(J, 3, 3) for the joints ``names``: each partner's rest frame mirrored into the
        joint's own (``models/mirror.py``); None where the frames are exact mirror images
        (the mirror then maps axis-angle (x, y, z) to (x, -y, -z))."""
        return None

    def native_parameters(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor,
        transl: torch.Tensor,
        right_hand_pose: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """The posed bodies (B, ...) as the model's own package takes them, where its
        convention differs from this interface's (SMPL-X: ``smplx.create()``'s y-up frame);
        empty where the interface's parameters are the model's own (anny)."""
        return {}

    def shape_summary(self) -> dict:
        """The body's shape, for results: the model's own parameters and, where the model
        can say, its age (years), height (m) and mass (kg)."""
        return {}

    def rig(self) -> Rig:
        """The skeleton and skin (:class:`Rig`) whose blend skinning gives this model's
        vertices from ``forward``'s ``joint_frames`` and ``joints``; a :class:`ConfigError`
        for a model whose vertices are not pure blend skinning."""
        raise ConfigError(
            f"{type(self).__name__} has no rig for export: its vertices are not pure linear "
            "blend skinning (SMPL-X adds pose corrective shapes); use the anny backend"
        )

    @abstractmethod
    def right_wrist_frame(self, output: ModelOutput) -> tuple[torch.Tensor, torch.Tensor]:
        """(R (B, 3, 3), t (B, 3)): the paired hand model's global orientation and translation
        that put its vertices on this posed body's right hand."""

    def left_wrist_frame(self, output: ModelOutput) -> tuple[torch.Tensor, torch.Tensor]:
        """The same for the left hand and the mirrored hand model (``MirroredHand`` of
        :meth:`make_hand_model`), posed with ``left_hand_pose``'s fingers."""
        raise ConfigError(f"{type(self).__name__} has no left wrist frame yet: use anny")

    @abstractmethod
    def make_hand_model(self) -> HandModel:
        """The hand model paired with this body (same shape, same finger joints)."""


def joint_limits_of(model: MeshModel, purpose: str) -> JointLimits:
    """``model.limits``, or a :class:`ConfigError` saying that ``purpose`` needs them."""
    if model.limits is None:
        raise ConfigError(
            f"{purpose} needs joint limits, which {type(model).__name__} does not have; "
            "use the anny backend (models.backend=anny)"
        )
    return model.limits

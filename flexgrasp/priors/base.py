"""Interfaces of the frozen generative priors the search composes.

The search only sees these: a pose prior (latent v -> body joint rotations), a pose-ground
prior (body pose -> pelvis pitch and roll w.r.t. the floor, plus a height), and a grasp
prior. Each backend (anny defaults, VPoser / GrabNet files) implements them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import roma
import torch

from flexgrasp.geometry.rotations import rotation_zyx, rotvec_to_rotmat


class PosePrior(ABC, torch.nn.Module):
    """A generative model of body poses: latent v (B, D) <-> pose (B, J, 3) axis-angle (radians)
    in the body model's joint frames, for the joints named in ``joint_names``."""

    latent_dim: int
    joint_names: list[str]

    @abstractmethod
    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        """latent (B, D) -> body pose (B, J, 3) axis-angle; differentiable."""

    @abstractmethod
    def encode(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """pose (B, J, 3) -> posterior mean and standard deviation, each (B, D)."""

    def sample(self, count: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(count, J, 3) poses decoded from latents drawn from N(0, I)."""
        device = next(self.parameters()).device
        latent = torch.randn(count, self.latent_dim, generator=generator).to(device)
        with torch.no_grad():
            return self.decode(latent)


@dataclass
class GroundPose:
    """Pelvis orientation relative to the floor predicted from a body pose.

    pitch: (B,) radians about the body's x axis (positive tips the head forward, towards -y);
    roll: (B,) radians about the body's y axis; height: (B,) pelvis height above the floor (m).
    """

    pitch: torch.Tensor
    roll: torch.Tensor
    height: torch.Tensor


class PoseGroundPrior(ABC, torch.nn.Module):
    """body pose (B, J, 3) -> :class:`GroundPose`. Only the yaw stays free in the search."""

    @abstractmethod
    def forward(self, pose: torch.Tensor) -> GroundPose: ...


def ground_orientation(
    pitch: torch.Tensor, roll: torch.Tensor, yaw: torch.Tensor | None = None
) -> torch.Tensor:
    """Global body orientation (B, 3, 3) = Rz(yaw) Ry(roll) Rx(pitch); radians."""
    return rotation_zyx(torch.zeros_like(pitch) if yaw is None else yaw, roll, pitch)


def pitch_roll_from_up(up_body: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The (pitch, roll) of :func:`ground_orientation` that turns ``up_body`` (B, 3), the floor's
    upward normal expressed in the body's frame, into the world's +z."""
    u = torch.nn.functional.normalize(up_body, dim=-1)
    pitch = torch.atan2(u[:, 1], u[:, 2])
    roll = torch.atan2(-u[:, 0], torch.hypot(u[:, 1], u[:, 2]))
    return pitch, roll


class Grasp:
    """A right-hand grasp in the object's frame (metres, radians).

    hand_pose: (B, Jh, 3) finger joints, axis-angle in the hand model's joint frames;
    global_orient: (B, 3, 3) world rotation of the hand's wrist frame;
    transl: (B, 3) wrist joint position; vertices: (B, Vh, 3) hand vertices;
    hand_rotmat: (B, Jh, 3, 3) the finger rotations as matrices (models take them as they
    are: cheaper and smoother to differentiate than axis-angle). A prior gives either form;
    the other is derived from it on first use (the search reads matrices only).
    """

    def __init__(
        self,
        global_orient: torch.Tensor,
        transl: torch.Tensor,
        vertices: torch.Tensor,
        hand_pose: torch.Tensor | None = None,
        hand_rotmat: torch.Tensor | None = None,
    ):
        if hand_pose is None and hand_rotmat is None:
            raise ValueError("a Grasp needs hand_pose or hand_rotmat")
        self.global_orient, self.transl, self.vertices = global_orient, transl, vertices
        self._hand_rotmat, self._hand_pose = hand_rotmat, hand_pose

    @property
    def hand_pose(self) -> torch.Tensor:
        if self._hand_pose is None:
            self._hand_pose = roma.rotmat_to_rotvec(self._hand_rotmat)
        return self._hand_pose

    @property
    def hand_rotmat(self) -> torch.Tensor:
        if self._hand_rotmat is None:
            self._hand_rotmat = rotvec_to_rotmat(self._hand_pose)
        return self._hand_rotmat


class GraspPrior(ABC, torch.nn.Module):
    """A generative model of right-hand grasps around an object.

    ``prepare(object_vertices, object_faces)`` encodes the object once; ``decode(latent,
    alpha, prepared)`` returns :class:`Grasp` for latents (B, D) and approach rotations alpha
    (B, 3) axis-angle: the object is rotated by alpha before it is encoded and the predicted
    hand is rotated back by alpha^-1, so alpha chooses where the hand comes from. Differentiable
    with respect to both latent and alpha.
    """

    latent_dim: int

    @abstractmethod
    def prepare(self, object_vertices: np.ndarray, object_faces: np.ndarray | None = None):
        """Encode the object once: vertices (V, 3) metres in the world, faces (F, 3) (None:
        a point cloud, with no inside). Returns what ``decode`` takes as ``prepared``."""

    @abstractmethod
    def decode(
        self,
        latent: torch.Tensor,
        alpha: torch.Tensor,
        prepared,
        vertex_ids: torch.Tensor | None = None,
        refine_iters: int | None = None,
    ) -> Grasp:
        """vertex_ids: (K,) hand vertices to return (all when None); refine_iters: passes of
        an iterative refinement, where the prior has one (None: its own default; fewer is
        faster, for the search's many candidates)."""

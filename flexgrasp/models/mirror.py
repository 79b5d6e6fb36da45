"""Left from right: mirror images of posed models about the body's sagittal plane.

The models' canonical frame has the body's right side at -x (``models/base.py``), so the
mirror is x -> -x: ``MIRROR = diag(-1, 1, 1)``. A left hand, or a body reaching with its left
hand, is the mirror image of a right one, when the model is symmetric and its joint frames
are mirror images of each other. Checked for anny (``tests/test_mirror.py``): the rest mesh is
symmetric to 0.3 mm, and every one of its 104 bones has a frame whose mirror is its partner's
frame with the local x axis flipped (``S_b = W_m(b)^T M W_b = M`` to 1e-6), except the three
neck bones, whose frames are rolled by 1-4 deg off the mirror. Under a mirror a local rotation
q of bone m(b) becomes ``S_b^T q S_b`` on bone b: for S_b = M, axis-angle (x, y, z) ->
(x, -y, -z), the rule SMPL-X's joints (world-aligned rest frames) follow too. anny's neck
needs its own S_b (:meth:`BodyModel.mirror_frames`): with M there, a head turned 0.7 rad is
1.1 cm off its mirror image; with them a random pose poses the reflected body to ~1.4 mm
(the rest pose's own asymmetry).

Sided joints are named ``*.L`` / ``*.R`` (anny) or ``left_*`` / ``right_*`` (SMPL-X).
"""

from __future__ import annotations

import numpy as np
import roma
import torch

from flexgrasp.models.base import HandModel, ModelOutput

#: the mirror of the canonical frame: x -> -x
MIRROR = np.diag([-1.0, 1.0, 1.0])


def mirror_name(name: str) -> str:
    """The joint's partner on the other side (itself for a joint on the midline)."""
    for a, b in ((".L", ".R"), (".R", ".L")):
        if name.endswith(a):
            return name[: -len(a)] + b
    for a, b in (("left_", "right_"), ("right_", "left_")):
        if name.startswith(a):
            return b + name[len(a) :]
    return name


def mirror_permutation(names: list[str]) -> np.ndarray:
    """(J,) for each joint the index of its partner in ``names``; raises if one is missing."""
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in names if mirror_name(n) not in index]
    if missing:
        raise ValueError(f"joints without a partner on the other side: {missing[:5]}")
    return np.array([index[mirror_name(n)] for n in names])


def mirror_rotvec(rotvec: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) of a rotation -> that of its mirror image M R M: (x, -y, -z)."""
    return rotvec * rotvec.new_tensor([1.0, -1.0, -1.0])


def mirror_rotmat(rotmat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> M R M."""
    m = rotmat.new_tensor(MIRROR)
    return m @ rotmat @ m


def mirror_pose(
    pose: torch.Tensor, names: list[str], frames: torch.Tensor | None = None
) -> torch.Tensor:
    """pose (B, J, 3) axis-angle for the joints ``names`` -> the mirrored pose: each joint j
    takes its partner's rotation q, mirrored: S_j^T q S_j.

    frames: (J, 3, 3) S_j = W_m(j)^T M W_j, the partner's rest frame mirrored into joint j's
    own (W the joints' rest orientations, :meth:`BodyModel.mirror_frames`); None: S_j = M for
    every joint (frames that are exact mirror images), where the rule is (x, -y, -z)."""
    perm = torch.as_tensor(mirror_permutation(names), device=pose.device)
    source = pose.index_select(1, perm)
    if frames is None:
        return mirror_rotvec(source)
    s = frames.to(pose)
    return roma.rotmat_to_rotvec(s.transpose(-1, -2) @ roma.rotvec_to_rotmat(source) @ s)


def mirror_points(points, plane_x: float = 0.0):
    """Points (..., 3) reflected about the plane x = ``plane_x`` (numpy or torch)."""
    out = points.clone() if isinstance(points, torch.Tensor) else np.array(points, dtype=float)
    out[..., 0] = 2.0 * plane_x - out[..., 0]
    return out


def mirror_faces(faces: np.ndarray) -> np.ndarray:
    """Triangles (F, 3) of a reflected mesh, wound the other way so they face outwards."""
    return np.ascontiguousarray(np.asarray(faces)[:, ::-1])


class MirroredHand(HandModel):
    """A left hand: the mirror image of a right :class:`HandModel` (same vertices, reflected;
    faces rewound). Its ``hand_pose`` and wrist frame are the left hand's own: a right hand
    posed with (pose, R, t) mirrors to this hand posed with (mirror_rotvec(pose), M R M, M t).
    ``right`` keeps the right hand's layer and regions for code that reads them."""

    def __init__(self, right: HandModel):
        super().__init__()
        self.right = right
        self.joint_names = [mirror_name(n) for n in right.joint_names]
        self.limits = None if right.limits is None else right.limits.mirrored(self.joint_names)
        self._faces = mirror_faces(right.faces)

    @property
    def layer(self):
        return self.right.layer

    @property
    def faces(self) -> np.ndarray:
        return self._faces

    @property
    def num_vertices(self) -> int:
        return self.right.num_vertices

    def forward(self, hand_pose, global_orient, transl, vertex_ids=None) -> ModelOutput:
        # axis-angle (B, Jh, 3) and (B, 3), or matrices (B, Jh, 3, 3) and (B, 3, 3)
        pose = mirror_rotvec(hand_pose) if hand_pose.dim() == 3 else mirror_rotmat(hand_pose)
        g = global_orient
        orient = mirror_rotvec(g) if g.dim() == 2 else mirror_rotmat(g)
        out = self.right(pose, orient, mirror_points(transl), vertex_ids=vertex_ids)
        frames = None if out.joint_frames is None else mirror_rotmat(out.joint_frames)
        return ModelOutput(mirror_points(out.vertices), mirror_points(out.joints), frames)

    def template_wrist(self) -> torch.Tensor:
        return mirror_points(self.right.template_wrist())

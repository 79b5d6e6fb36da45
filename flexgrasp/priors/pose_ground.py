"""The pose-ground prior: a small MLP from a body pose to the pelvis pitch and roll relative
to the floor and the pelvis height (FLEX, section 5: only the yaw stays free).

The official ``pgp.pth`` is a plain state dict ``fc1`` (63 -> 32), ``fc2`` (32 -> 3) over the
21 SMPL-X body joints in axis-angle. We read its three outputs as (pitch, roll) in radians and
the pelvis height in metres, in the convention of :func:`flexgrasp.priors.base.ground_orientation`.
The anny default has the same two layers over anny's 33 bones.

That prior was trained on the mean adult. For other anny shapes, :class:`ShapedPoseGround`
adds a learned correction that reads the shape's sliders as well, and is exactly zero at the
mean adult (``flexgrasp train pose-ground-shape``; README "Body shapes").
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from flexgrasp.errors import ModelFileError
from flexgrasp.priors.base import GroundPose, PoseGroundPrior
from flexgrasp.safe_files import load_torch_file


class PoseGroundMLP(PoseGroundPrior):
    """fc1 (3J -> hidden), ReLU, fc2 (hidden -> 3). pose (B, J, 3) -> GroundPose."""

    def __init__(self, num_joints: int, hidden: int = 32):
        super().__init__()
        self.num_joints, self.hidden = num_joints, hidden
        self.fc1 = nn.Linear(3 * num_joints, hidden)
        self.fc2 = nn.Linear(hidden, 3)

    def forward(self, pose: torch.Tensor) -> GroundPose:
        if pose.shape[1:] != (self.num_joints, 3):
            raise ValueError(f"pose must be (B, {self.num_joints}, 3), got {tuple(pose.shape)}")
        out = self.fc2(torch.relu(self.fc1(pose.reshape(pose.shape[0], -1))))
        return GroundPose(pitch=out[:, 0], roll=out[:, 1], height=out[:, 2])

    def to_file(self, path: str | Path, **meta) -> None:
        torch.save(
            {
                "kind": "flexgrasp.PoseGroundMLP",
                "num_joints": self.num_joints,
                "hidden": self.hidden,
                "state_dict": self.state_dict(),
                "meta": meta,
            },
            path,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> PoseGroundMLP:
        """A flexgrasp file (``to_file``) or the official ``pgp.pth`` state dict."""
        data = load_torch_file(path)
        meta = {}
        if isinstance(data, dict) and data.get("kind") == "flexgrasp.PoseGroundMLP":
            state, meta = data["state_dict"], data.get("meta", {})
        elif isinstance(data, dict) and "fc1.weight" in data:
            state = data
        elif isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
            state = data["state_dict"]
        else:
            raise ModelFileError(f"{path} holds no fc1/fc2 state dict of a pose-ground prior")
        try:
            hidden, n_in = state["fc1.weight"].shape
            if n_in % 3 or state["fc2.weight"].shape != (3, hidden):
                raise KeyError
        except (KeyError, AttributeError):
            raise ModelFileError(
                f"{path}: expected fc1 (3J -> H) and fc2 (H -> 3) weights"
            ) from None
        model = cls(n_in // 3, hidden)
        model.load_state_dict(state)
        model.meta = meta
        return model.eval().requires_grad_(False)


#: the anny sliders a shape correction reads, in this order (0-1 each)
SHAPE_KEYS = ("gender", "age", "muscle", "weight", "height", "proportions")


class ShapeCorrectionMLP(nn.Module):
    """fc1 (3J + S -> hidden), ReLU, fc2 (hidden -> 3): (pose (B, J, 3), sliders (B, S)) ->
    (B, 3) change of (pitch, roll) radians and pelvis height (m), read as the difference to
    the same pose at the ``reference`` sliders (S,), so that it vanishes there."""

    def __init__(self, num_joints: int, reference: Mapping[str, float], hidden: int = 256):
        super().__init__()
        self.num_joints, self.hidden = num_joints, hidden
        self.fc1 = nn.Linear(3 * num_joints + len(SHAPE_KEYS), hidden)
        self.fc2 = nn.Linear(hidden, 3)
        self.register_buffer("reference", sliders_of(reference))

    def raw(self, pose: torch.Tensor, sliders: torch.Tensor) -> torch.Tensor:
        x = torch.cat([pose.reshape(pose.shape[0], -1), sliders.expand(len(pose), -1)], 1)
        return self.fc2(torch.relu(self.fc1(x)))

    def forward(self, pose: torch.Tensor, sliders: torch.Tensor) -> torch.Tensor:
        return self.raw(pose, sliders) - self.raw(pose, self.reference[None])

    def to_file(self, path: str | Path, **meta) -> None:
        torch.save(
            {
                "kind": "flexgrasp.ShapeCorrectionMLP",
                "num_joints": self.num_joints,
                "hidden": self.hidden,
                "reference": dict(zip(SHAPE_KEYS, self.reference.tolist(), strict=True)),
                "state_dict": {k: v for k, v in self.state_dict().items() if k != "reference"},
                "meta": meta,
            },
            path,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> ShapeCorrectionMLP:
        data = load_torch_file(path)
        if not (isinstance(data, dict) and data.get("kind") == "flexgrasp.ShapeCorrectionMLP"):
            raise ModelFileError(
                f"{path} is not a flexgrasp shape correction of a pose-ground prior"
            )
        model = cls(data["num_joints"], data["reference"], data["hidden"])
        model.load_state_dict(data["state_dict"], strict=False)
        model.meta = data.get("meta", {})
        return model.eval().requires_grad_(False)


def sliders_of(phenotype: Mapping[str, float]) -> torch.Tensor:
    """(S,) the :data:`SHAPE_KEYS` sliders of an anny phenotype (float32)."""
    missing = [k for k in SHAPE_KEYS if k not in phenotype]
    if missing:
        raise ValueError(f"the phenotype lacks the sliders {missing}")
    return torch.tensor([float(phenotype[k]) for k in SHAPE_KEYS])


class ShapedPoseGround(PoseGroundPrior):
    """The pose-ground prior of one anny body shape: ``base`` (trained on the mean adult) plus
    ``correction`` at this shape's ``phenotype`` sliders. At the correction's reference shape
    the outputs are ``base``'s, bit for bit."""

    def __init__(
        self, base: PoseGroundMLP, correction: ShapeCorrectionMLP, phenotype: Mapping[str, float]
    ):
        super().__init__()
        self.base, self.correction = base, correction
        self.register_buffer("sliders", sliders_of(phenotype)[None])

    def forward(self, pose: torch.Tensor) -> GroundPose:
        g = self.base(pose)
        d = self.correction(pose, self.sliders)
        return GroundPose(pitch=g.pitch + d[:, 0], roll=g.roll + d[:, 1], height=g.height + d[:, 2])

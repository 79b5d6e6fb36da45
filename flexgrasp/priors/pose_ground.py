"""The pose-ground prior: a small MLP from a body pose to the pelvis pitch and roll relative
to the floor and the pelvis height (FLEX, section 5: only the yaw stays free).

The official ``pgp.pth`` is a plain state dict ``fc1`` (63 -> 32), ``fc2`` (32 -> 3) over the
21 SMPL-X body joints in axis-angle. We read its three outputs as (pitch, roll) in radians and
the pelvis height in metres, in the convention of :func:`flexgrasp.priors.base.ground_orientation`.
The anny default has the same two layers over anny's 33 bones.
"""

from __future__ import annotations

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

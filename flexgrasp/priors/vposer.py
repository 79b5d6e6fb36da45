"""VPoser-style pose VAEs: the VPoser v2 network (loads the released V02_05 files) and the
same network over anny's bones, which the project trains itself.

The layer layout follows VPoser v2 exactly, so the released ``state_dict`` (keys prefixed
``vp_model.``) loads without renaming: encoder BN(63) Linear(63, 512) LeakyReLU BN(512)
Dropout Linear(512, 512) Linear(512, 512) -> mu / logvar Linear(512, 32); decoder
Linear(32, 512) LeakyReLU Dropout Linear(512, 512) LeakyReLU Linear(512, 126) -> 21 joints
in the 6D rotation representation. The posterior scale is softplus(logvar), as in VPoser.

The anny prior keeps the layers but decodes into each joint's anatomical box instead of 6D:
``pose = lower + (upper - lower) * sigmoid(x)``, so every decoded pose lies within the joint
limits by construction (the search can never leave them).
"""

from __future__ import annotations

from pathlib import Path

import roma
import torch
import yaml
from torch import nn

from flexgrasp.errors import ModelFileError
from flexgrasp.geometry.rotations import rot6d_to_rotmat
from flexgrasp.models.joint_limits import JointLimits
from flexgrasp.priors.base import PosePrior
from flexgrasp.safe_files import load_torch_file

#: SMPL-X body joints VPoser covers (pelvis excluded), in SMPL-X order
SMPLX_BODY_JOINTS: list[str] = [
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
]


class _NormalHead(nn.Module):
    def __init__(self, features: int, latent_dim: int):
        super().__init__()
        self.mu = nn.Linear(features, latent_dim)
        self.logvar = nn.Linear(features, latent_dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.mu(x), nn.functional.softplus(self.logvar(x))


class PoseVAE(PosePrior):
    """VPoser v2 layers over ``len(joint_names)`` joints.

    output: "rot6d" (VPoser) or "box" (decoded into ``limits``; requires them).
    Shapes: latent (B, latent_dim) <-> pose (B, J, 3) axis-angle radians.
    """

    def __init__(
        self,
        joint_names: list[str],
        latent_dim: int = 32,
        num_neurons: int = 512,
        output: str = "rot6d",
        limits: JointLimits | None = None,
    ):
        super().__init__()
        if output not in ("rot6d", "box"):
            raise ValueError(f"output must be 'rot6d' or 'box', got '{output}'")
        if output == "box" and limits is None:
            raise ValueError("output='box' needs joint limits")
        self.joint_names = list(joint_names)
        self.latent_dim, self.num_neurons, self.output = latent_dim, num_neurons, output
        n_in = 3 * len(joint_names)
        n_out = (6 if output == "rot6d" else 3) * len(joint_names)
        self.encoder_net = nn.Sequential(
            nn.Flatten(),
            nn.BatchNorm1d(n_in),
            nn.Linear(n_in, num_neurons),
            nn.LeakyReLU(),
            nn.BatchNorm1d(num_neurons),
            nn.Dropout(0.1),
            nn.Linear(num_neurons, num_neurons),
            nn.Linear(num_neurons, num_neurons),
            _NormalHead(num_neurons, latent_dim),
        )
        self.decoder_net = nn.Sequential(
            nn.Linear(latent_dim, num_neurons),
            nn.LeakyReLU(),
            nn.Dropout(0.1),
            nn.Linear(num_neurons, num_neurons),
            nn.LeakyReLU(),
            nn.Linear(num_neurons, n_out),
        )
        if limits is not None:
            self.register_buffer("lower", limits.lower.clone())
            self.register_buffer("upper", limits.upper.clone())

    def encode(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encoder_net(pose.reshape(pose.shape[0], -1))

    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        raw = self.decoder_net(latent).reshape(latent.shape[0], len(self.joint_names), -1)
        if self.output == "rot6d":
            return roma.rotmat_to_rotvec(rot6d_to_rotmat(raw))
        return self.lower + (self.upper - self.lower) * torch.sigmoid(raw)

    def forward(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Training pass: (reconstructed pose (B, J, 3), mu, std), reparameterized sample."""
        mu, std = self.encode(pose)
        latent = mu + std * torch.randn_like(std)
        return self.decode(latent), mu, std

    def to_file(self, path: str | Path, **meta) -> None:
        """Save weights and the constructor arguments (one ``.pt``)."""
        torch.save(
            {
                "kind": "flexgrasp.PoseVAE",
                "joint_names": self.joint_names,
                "latent_dim": self.latent_dim,
                "num_neurons": self.num_neurons,
                "output": self.output,
                "state_dict": self.state_dict(),
                "meta": meta,
            },
            path,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> PoseVAE:
        data = load_torch_file(path)
        if not isinstance(data, dict) or data.get("kind") != "flexgrasp.PoseVAE":
            raise ModelFileError(f"{path} is not a flexgrasp pose prior (PoseVAE.to_file)")
        limits = None
        if data["output"] == "box":
            sd = data["state_dict"]
            limits = JointLimits(data["joint_names"], sd["lower"], sd["upper"])
        model = cls(
            data["joint_names"], data["latent_dim"], data["num_neurons"], data["output"], limits
        )
        model.load_state_dict(data["state_dict"])
        model.meta = data.get("meta", {})
        return model.eval().requires_grad_(False)


def load_vposer(path: str | Path) -> PoseVAE:
    """The released VPoser v2 (V02_05): ``path`` is the experiment folder (with a ``.yaml`` and
    ``snapshots/*.ckpt``) or a ``.ckpt`` file (its folder's yaml is used when present).

    Returns a frozen :class:`PoseVAE` over the 21 SMPL-X body joints.
    """
    path = Path(path)
    if path.is_dir():
        ckpts = sorted(path.glob("snapshots/*.ckpt")) or sorted(path.glob("*.ckpt"))
        if not ckpts:
            raise ModelFileError(
                f"no VPoser checkpoint (*.ckpt or snapshots/*.ckpt) in {path}; point "
                "priors.vposer_path at the V02_05 folder"
            )
        ckpt, folder = ckpts[-1], path
    else:
        ckpt, folder = path, path.parent
        if folder.name == "snapshots":
            folder = folder.parent
    latent_dim, num_neurons = 32, 512
    yamls = sorted(folder.glob("*.yaml"))
    if yamls:
        try:
            params = (yaml.safe_load(yamls[0].read_text()) or {}).get("model_params", {})
        except yaml.YAMLError as exc:
            raise ModelFileError(f"cannot parse {yamls[0]}: {exc}") from exc
        latent_dim = int(params.get("latentD", latent_dim))
        num_neurons = int(params.get("num_neurons", num_neurons))
    data = load_torch_file(ckpt)
    state = data.get("state_dict", data) if isinstance(data, dict) else None
    if not isinstance(state, dict):
        raise ModelFileError(f"{ckpt} holds no state_dict")
    state = {k[len("vp_model.") :]: v for k, v in state.items() if k.startswith("vp_model.")}
    # The released encoder starts with a flatten layer at index 0, like ours.
    model = PoseVAE(SMPLX_BODY_JOINTS, latent_dim, num_neurons, "rot6d")
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as exc:  # shape mismatch
        raise ModelFileError(f"{ckpt} does not match VPoser v2: {exc}") from None
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ModelFileError(
            f"{ckpt} does not match VPoser v2: missing {missing[:4]}, unexpected {unexpected[:4]}"
        )
    return model.eval().requires_grad_(False)

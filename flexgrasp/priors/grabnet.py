"""GrabNet-style grasp prior: CoarseNet (a BPS-conditioned cVAE) and RefineNet (iterative
correction from hand-to-object distances), with the layer names and sizes of the released
GrabNet weights (``coarsenet.pt``, ``refinenet.pt``, ``bps.npz``), and the same networks
sized for the anny hand, which this project trains itself.

Sizes (GrabNet, MANO): BPS 4096 points; CoarseNet enc_bn1 BN(4108), enc_rb1 4108 -> 512,
enc_rb2 4620 -> 512, enc_mu / enc_var 512 -> 16, dec_bn1 BN(4096), dec_rb1 4112 -> 512,
dec_rb2 4624 -> 512, dec_pose 512 -> 96 (16 joints in 6D), dec_trans 512 -> 3. RefineNet bn1
BN(778), rb1 877 -> 512, rb2 / rb3 1389 -> 512, out_p 512 -> 96, out_t 512 -> 3, three
iterations. Conditioning of the encoder: BPS (4096) + wrist rotation (9) + translation (3).

The 6D layout is the first two columns of each rotation matrix, row-major (3, 2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh
from torch import nn

from flexgrasp.errors import ModelFileError
from flexgrasp.geometry.bps import load_bps_basis
from flexgrasp.geometry.rotations import (
    as_rotmat,
    rot6d_to_rotmat,
    rotate_points,
    rotmat_to_rot6d,
)
from flexgrasp.geometry.sdf import SDFGrid
from flexgrasp.priors.base import Grasp, GraspPrior
from flexgrasp.safe_files import load_torch_file


class ResBlock(nn.Module):
    """GrabNet's residual block: fc1 -> bn1 -> LeakyReLU(0.2) -> fc2 -> bn2, plus a skip (fc3
    when the sizes differ)."""

    def __init__(self, n_in: int, n_out: int, n_neurons: int = 256):
        super().__init__()
        self.n_in, self.n_out = n_in, n_out
        self.fc1 = nn.Linear(n_in, n_neurons)
        self.bn1 = nn.BatchNorm1d(n_neurons)
        self.fc2 = nn.Linear(n_neurons, n_out)
        self.bn2 = nn.BatchNorm1d(n_out)
        if n_in != n_out:
            self.fc3 = nn.Linear(n_in, n_out)
        self.ll = nn.LeakyReLU(negative_slope=0.2)

    def forward(self, x: torch.Tensor, final_nl: bool = True) -> torch.Tensor:
        skip = x if self.n_in == self.n_out else self.ll(self.fc3(x))
        out = self.bn2(self.fc2(self.ll(self.bn1(self.fc1(x)))))
        out = skip + out
        return self.ll(out) if final_nl else out


class CoarseNet(nn.Module):
    """cVAE over (wrist rotation, translation) conditioned on the object's BPS; decodes
    ``n_joints`` rotations (wrist first) in 6D and the wrist translation."""

    def __init__(
        self, n_bps: int = 4096, n_joints: int = 16, latent_dim: int = 16, n_neurons: int = 512
    ):
        super().__init__()
        self.latent_dim, self.n_joints, self.n_bps = latent_dim, n_joints, n_bps
        n_cond = n_bps + 12
        self.enc_bn1 = nn.BatchNorm1d(n_cond)
        self.enc_rb1 = ResBlock(n_cond, n_neurons)
        self.enc_rb2 = ResBlock(n_neurons + n_cond, n_neurons)
        self.enc_mu = nn.Linear(n_neurons, latent_dim)
        self.enc_var = nn.Linear(n_neurons, latent_dim)
        self.do = nn.Dropout(p=0.1)
        self.dec_bn1 = nn.BatchNorm1d(n_bps)
        self.dec_rb1 = ResBlock(latent_dim + n_bps, n_neurons)
        self.dec_rb2 = ResBlock(n_neurons + latent_dim + n_bps, n_neurons)
        self.dec_pose = nn.Linear(n_neurons, n_joints * 6)
        self.dec_trans = nn.Linear(n_neurons, 3)

    def encode(self, bps: torch.Tensor, wrist_rot: torch.Tensor, transl: torch.Tensor):
        """bps (B, n_bps) metres, wrist_rot (B, 3, 3), transl (B, 3) -> (mu, std) (B, D)."""
        x0 = torch.cat([bps, wrist_rot.reshape(-1, 9), transl], 1)
        x = self.enc_rb1(self.enc_bn1(x0), True)
        x = self.enc_rb2(torch.cat([x0, x], 1), True)
        return self.enc_mu(x), nn.functional.softplus(self.enc_var(x))

    def decode(self, latent: torch.Tensor, bps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> rotations (B, n_joints, 3, 3) (wrist first) and wrist translation (B, 3)."""
        x0 = torch.cat([latent, self.dec_bn1(bps)], 1)
        x = self.dec_rb1(x0, True)
        x = self.dec_rb2(torch.cat([x0, x], 1), True)
        rot = rot6d_to_rotmat(self.dec_pose(x).reshape(-1, self.n_joints, 6))
        return rot, self.dec_trans(x)


class RefineNet(nn.Module):
    """Corrects (rotations, translation) from the signed hand-to-object distances of
    ``n_points`` hand points; ``refine`` runs it ``n_iters`` times."""

    def __init__(
        self, n_points: int = 778, n_joints: int = 16, n_neurons: int = 512, n_iters: int = 3
    ):
        super().__init__()
        self.n_iters, self.n_joints = n_iters, n_joints
        n_in = n_points + n_joints * 6 + 3
        self.bn1 = nn.BatchNorm1d(n_points)
        self.rb1 = ResBlock(n_in, n_neurons)
        self.rb2 = ResBlock(n_in + n_neurons, n_neurons)
        self.rb3 = ResBlock(n_in + n_neurons, n_neurons)
        self.out_p = nn.Linear(n_neurons, n_joints * 6)
        self.out_t = nn.Linear(n_neurons, 3)
        self.dout = nn.Dropout(0.3)

    def step(self, h2o: torch.Tensor, pose6d: torch.Tensor, transl: torch.Tensor):
        """One correction: h2o (B, n_points) metres, pose6d (B, n_joints * 6), transl (B, 3)
        -> updated (pose6d, transl)."""
        x0 = torch.cat([self.bn1(h2o), pose6d, transl], 1)
        x = self.dout(self.rb1(x0))
        x = self.dout(self.rb2(torch.cat([x, x0], 1)))
        x = self.dout(self.rb3(torch.cat([x, x0], 1)))
        return pose6d + self.out_p(x), transl + self.out_t(x)


class ObjectCode:
    """An object prepared for the grasp prior: one distance grid over a cube around it,
    read by differentiable trilinear interpolation, serves every BPS encoding under every
    approach rotation (basis points are rotated instead of the object, docs/method.md
    "Performance") and the hand-to-object distances of RefineNet.

    center: (3,) the object's bounding-box centre (the networks see the object centred);
    grid: distances (m) to the nearest of the object's surface points in the centred frame,
    negative inside when faces were given.
    """

    def __init__(self, center: torch.Tensor, grid: SDFGrid):
        self.center, self.grid = center, grid

    @classmethod
    def build(
        cls,
        vertices,
        faces=None,
        radius_m: float = 0.17,
        voxel_m: float = 0.004,
        surface_points: int = 4096,
        seed: int = 0,
    ) -> ObjectCode:
        """vertices (V, 3) metres, faces (F, 3) or None (then no inside): ``surface_points``
        seeded surface samples plus the vertices, on a cube of half-side ``radius_m`` (more
        for objects larger than that)."""
        v = np.asarray(vertices, dtype=np.float64)
        center = 0.5 * (v.min(0) + v.max(0))
        v = v - center
        has_faces = faces is not None and len(faces)
        if has_faces:
            mesh = trimesh.Trimesh(v, np.asarray(faces), process=False)
            pts, _ = trimesh.sample.sample_surface(mesh, surface_points, seed=seed)
            pts = np.concatenate([pts, v])
        else:
            pts = v
        half = max(radius_m, float(np.abs(v).max()) + 0.05)
        inside = (v, np.asarray(faces, dtype=np.int64)) if has_faces else None
        grid = SDFGrid.from_points(pts, half, voxel_m, inside=inside)
        return cls(torch.tensor(center, dtype=torch.float32), grid)

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., 3) in the centred object frame -> distances (...); differentiable
        w.r.t. the points. Outside the lattice: the border value plus the distance to it."""
        if self.grid.values.device != points.device:
            self.grid = self.grid.to(points.device)
        return self.grid(points)


class GrabNetPrior(GraspPrior):
    """Grasp prior = CoarseNet + RefineNet over a BPS basis and a hand model.

    Frames: the networks work in the approach frame, where the centred object has been
    rotated by alpha^-1; outputs are rotated back by alpha and shifted to the object frame.
    ``wrist_offset`` converts the network's translation to the hand model's wrist position
    (MANO: the rest wrist joint, since GrabNet predicts MANO's ``transl``; anny: zero).
    """

    def __init__(
        self,
        hand,
        basis: torch.Tensor,
        coarse: CoarseNet,
        refine: RefineNet,
        point_ids: torch.Tensor,
        wrist_offset: torch.Tensor | None = None,
    ):
        super().__init__()
        self.hand, self.coarse, self.refine = hand, coarse, refine
        self.register_buffer("basis", basis.float())
        self.register_buffer("point_ids", torch.as_tensor(point_ids, dtype=torch.long))
        self.register_buffer(
            "wrist_offset", torch.zeros(3) if wrist_offset is None else wrist_offset.float()
        )
        self.latent_dim = coarse.latent_dim

    def prepare(self, object_vertices, object_faces=None) -> ObjectCode:
        return ObjectCode.build(object_vertices, object_faces)

    def _pose_hand(self, rot: torch.Tensor, transl: torch.Tensor, vertex_ids=None):
        # finger rotations go to the hand model as matrices: no round trip through axis-angle
        return self.hand(rot[:, 1:], rot[:, 0], transl + self.wrist_offset, vertex_ids=vertex_ids)

    def decode_canonical(
        self,
        latent: torch.Tensor,
        alpha_rot: torch.Tensor,
        code: ObjectCode,
        refine_iters: int | None = None,
    ):
        """-> rotations (B, J, 3, 3) and translation (B, 3) in the approach frame."""
        bps = code.distance(rotate_points(self.basis, alpha_rot))
        rot, transl = self.coarse.decode(latent, bps)
        iters = self.refine.n_iters if refine_iters is None else refine_iters
        pose6d = rotmat_to_rot6d(rot).flatten(1)
        for _ in range(iters):
            pts = self._pose_hand(rot, transl, self.point_ids).vertices
            h2o = code.distance(pts @ alpha_rot.transpose(1, 2))
            pose6d, transl = self.refine.step(h2o, pose6d, transl)
            rot = rot6d_to_rotmat(pose6d.reshape(len(latent), -1, 6))
        return rot, transl

    def decode(
        self,
        latent: torch.Tensor,
        alpha: torch.Tensor,
        code: ObjectCode,
        vertex_ids: torch.Tensor | None = None,
        refine_iters: int | None = None,
    ):
        A = as_rotmat(alpha, 2)
        rot, transl = self.decode_canonical(latent, A, code, refine_iters)
        wrist = A @ rot[:, 0]
        wrist_pos = (A @ (transl + self.wrist_offset)[..., None])[..., 0] + code.center
        verts = self.hand(rot[:, 1:], wrist, wrist_pos, vertex_ids=vertex_ids).vertices
        return Grasp(global_orient=wrist, transl=wrist_pos, vertices=verts, hand_rotmat=rot[:, 1:])


def save_grasp_prior(prior: GrabNetPrior, path, **meta) -> None:
    """The anny grasp prior as one ``.pt`` (both networks, basis, hand points, metadata)."""
    torch.save(
        {
            "kind": "flexgrasp.GrabNetPrior",
            "n_bps": prior.coarse.n_bps,
            "n_joints": prior.coarse.n_joints,
            "latent_dim": prior.latent_dim,
            "n_points": len(prior.point_ids),
            "refine_iters": prior.refine.n_iters,
            "coarse_neurons": prior.coarse.dec_pose.in_features,
            "refine_neurons": prior.refine.out_p.in_features,
            # float16 weights halve the file (the package budget); loading restores float32
            "coarse": _half(prior.coarse.state_dict()),
            "refine": _half(prior.refine.state_dict()),
            "basis": prior.basis,
            "point_ids": prior.point_ids,
            "meta": meta,
        },
        path,
    )


def _half(state: dict) -> dict:
    return {k: v.half() if v.is_floating_point() else v for k, v in state.items()}


def _full(state: dict) -> dict:
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}


def load_grasp_prior(path, hand) -> GrabNetPrior:
    """A grasp prior written by :func:`save_grasp_prior`, on ``hand`` (the anny hand)."""
    data = load_torch_file(path)
    if not isinstance(data, dict) or data.get("kind") != "flexgrasp.GrabNetPrior":
        raise ModelFileError(f"{path} is not a flexgrasp grasp prior (save_grasp_prior)")
    if data["n_joints"] != hand.num_joints + 1:
        raise ModelFileError(
            f"{path} was trained for a hand with {data['n_joints'] - 1} finger joints; this "
            f"hand model has {hand.num_joints}"
        )
    # files written before the widths were stored used 512 units
    widths = data.get("coarse_neurons", 512), data.get("refine_neurons", 512)
    coarse = CoarseNet(data["n_bps"], data["n_joints"], data["latent_dim"], n_neurons=widths[0])
    refine = RefineNet(data["n_points"], data["n_joints"], widths[1], n_iters=data["refine_iters"])
    coarse.load_state_dict(_full(data["coarse"]))
    refine.load_state_dict(_full(data["refine"]))
    prior = GrabNetPrior(hand, data["basis"], coarse, refine, data["point_ids"])
    prior.meta = data.get("meta", {})
    return prior.eval().requires_grad_(False)


def load_grabnet(folder, hand) -> GrabNetPrior:
    """The released GrabNet: ``folder`` holds ``coarsenet.pt``, ``refinenet.pt`` and
    ``bps.npz``; ``hand`` is the MANO hand model (:class:`flexgrasp.models.smplx_model.ManoHand`).
    """
    folder = Path(folder)
    files = {n: folder / n for n in ("coarsenet.pt", "refinenet.pt", "bps.npz")}
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise ModelFileError(f"GrabNet files missing: {missing} (set priors.grabnet_path)")
    basis = torch.as_tensor(load_bps_basis(files["bps.npz"]), dtype=torch.float32)
    coarse, refine = CoarseNet(len(basis), 16, 16), RefineNet(778, 16)
    for net, key in ((coarse, "coarsenet.pt"), (refine, "refinenet.pt")):
        state = load_torch_file(files[key])
        if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
        # refinenet.pt also carries the MANO layer used in training (rhm_train.*)
        state = {k: v for k, v in state.items() if not k.startswith("rhm_train.")}
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ModelFileError(f"{files[key]} does not match GrabNet's layout: {exc}") from None
    prior = GrabNetPrior(
        hand, basis, coarse, refine, torch.arange(778), wrist_offset=hand.template_wrist()
    )
    return prior.eval().requires_grad_(False)

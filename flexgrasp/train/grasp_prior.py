"""`flexgrasp train grasp-prior`: synthesize anny grasps on the GRAB training objects and
train the GrabNet-style prior on them, reproducibly from one seed."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import roma
import torch

from flexgrasp.data import GRASP_PRIOR_FILE
from flexgrasp.data.objects import GRAB_OBJECTS, HELD_OUT_OBJECTS, load_object
from flexgrasp.geometry.bps import make_bps_basis
from flexgrasp.geometry.rotations import approach_frames, rot6d_to_rotmat, rotmat_to_rot6d
from flexgrasp.geometry.sampling import farthest_point_sampling
from flexgrasp.models.hand_regions import HandRegions
from flexgrasp.priors.grabnet import (
    CoarseNet,
    GrabNetPrior,
    ObjectCode,
    RefineNet,
    save_grasp_prior,
)
from flexgrasp.safe_files import load_torch_file
from flexgrasp.train.grasp_synthesis import GraspSynthesis, object_sdf, synthesize


@dataclass
class GraspPriorTraining:
    seed: int = 0
    objects: list[str] = field(
        default_factory=lambda: [o for o in GRAB_OBJECTS if o not in HELD_OUT_OBJECTS]
    )
    per_object: int = 128  # grasps attempted per object (uniform approach directions)
    batch: int = 64
    synthesis: GraspSynthesis = field(default_factory=GraspSynthesis)


def synthesize_dataset(hand, cfg: GraspPriorTraining, log=print) -> dict:
    """Kept grasps of every training object: object index, alpha (approach frame), hand pose,
    wrist rotation and translation (object frame), plus per-object statistics."""
    regions = HandRegions(hand)
    gen = torch.Generator().manual_seed(cfg.seed)
    rows = {k: [] for k in ("object", "alpha", "hand_pose", "global_orient", "transl")}
    stats = {}
    for oi, name in enumerate(cfg.objects):
        t0 = time.perf_counter()
        mesh = load_object(name)
        sdf = object_sdf(mesh)
        kept = 0
        for start in range(0, cfg.per_object, cfg.batch):
            n = min(cfg.batch, cfg.per_object - start)
            d = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
            alpha = approach_frames(d, 2 * np.pi * torch.rand(n, generator=gen))
            out = synthesize(hand, regions, mesh, sdf, alpha, cfg.synthesis, gen)
            k = out["keep"]
            rows["object"].append(torch.full((int(k.sum()),), oi, dtype=torch.long))
            for key in ("alpha", "hand_pose", "global_orient", "transl"):
                rows[key].append(out[key][k])
            kept += int(k.sum())
        stats[name] = {"kept": kept, "tried": cfg.per_object}
        log(f"  {name}: {kept}/{cfg.per_object} grasps kept ({time.perf_counter() - t0:.0f} s)")
    data = {k: torch.cat(v) for k, v in rows.items()}
    data["object_names"] = list(cfg.objects)
    data["stats"] = stats
    return data


@dataclass
class GraspNetTraining:
    seed: int = 0
    # sized for the 2-core CPU budget of 50 ms per 500 decodes (GrabNet: 4,096 basis points,
    # 778 hand points, 512 units, 3 refinements)
    n_bps: int = 512
    n_points: int = 256  # hand points RefineNet reads
    coarse_neurons: int = 512
    refine_neurons: int = 256
    refine_iters: int = 2  # RefineNet passes in training (each pass has its loss)
    decode_refine_iters: int = 1  # passes the shipped prior runs (the 50 ms budget)
    latent_dim: int = 16
    epochs_coarse: int = 40
    epochs_refine: int = 20
    batch: int = 128
    kl_weight: float = 5e-3
    # approach rotations jittered per axis in training, so that nearby alphas decode grasps
    # too (the cVAE's latent absorbs the jitter: 15 deg gave a 12-13 deg direction error)
    alpha_jitter_deg: float = 5.0
    # RefineNet only, on every hand vertex: depth inside the object (cm, summed over the
    # vertices), and the distance to the surface (cm, mean) of the vertices that touch it in
    # the training grasp. On CoarseNet a penetration loss turned the hand away from the
    # object (session 2: direction error 93-152 deg), so CoarseNet has none.
    penetration_weight: float = 0.05
    contact_weight: float = 1.0
    contact_m: float = 0.003
    # squared Frobenius error of the wrist rotation, both networks: the anny palm can also be
    # turned by its metacarpal joints, so vertex losses alone let one run settle on wrists
    # 21 deg off the training grasps' (the palm then misses the approach by 23 deg)
    wrist_weight: float = 10.0


def _random_rotations(n: int, deg: float, gen: torch.Generator) -> torch.Tensor:
    return roma.rotvec_to_rotmat(torch.randn(n, 3, generator=gen) * np.deg2rad(deg))


def make_grasp_prior(hand, cfg: GraspNetTraining):
    basis = torch.as_tensor(
        make_bps_basis(cfg.n_bps, radius_m=0.15, seed=cfg.seed), dtype=torch.float32
    )
    with torch.no_grad():
        rest = hand(torch.zeros(1, hand.num_joints, 3), torch.eye(3)[None], torch.zeros(1, 3))
    ids = np.sort(farthest_point_sampling(rest.vertices[0].numpy(), cfg.n_points))
    n_joints = hand.num_joints + 1
    torch.manual_seed(cfg.seed)  # the initial weights, whatever ran before in this process
    coarse = CoarseNet(cfg.n_bps, n_joints, cfg.latent_dim, n_neurons=cfg.coarse_neurons)
    refine = RefineNet(
        cfg.n_points, n_joints, n_neurons=cfg.refine_neurons, n_iters=cfg.decode_refine_iters
    )
    # RefineNet starts as the identity: its corrections grow from zero
    for layer in (refine.out_p, refine.out_t):
        torch.nn.init.zeros_(layer.weight)
        torch.nn.init.zeros_(layer.bias)
    return GrabNetPrior(hand, basis, coarse, refine, torch.as_tensor(ids))


def train_grasp_networks(prior, data: dict, codes: list, cfg: GraspNetTraining, log=print):
    """Train CoarseNet (cVAE, vertex L1 + KL) then RefineNet (from perturbed grasps) in the
    approach frame; alpha is jittered so that any nearby approach decodes a grasp."""
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    ids = prior.point_ids
    n = len(data["object"])
    fingers = roma.rotvec_to_rotmat(data["hand_pose"])

    def batch_targets(idx):
        A = data["alpha"][idx] @ _random_rotations(len(idx), cfg.alpha_jitter_deg, gen)
        R_c = A.transpose(1, 2) @ data["global_orient"][idx]
        t_c = (A.transpose(1, 2) @ data["transl"][idx][..., None])[..., 0]
        rot = torch.cat([R_c[:, None], fingers[idx]], 1)
        bps = codes_distance(codes, data["object"][idx], prior.basis @ A.transpose(1, 2))
        with torch.no_grad():
            target = prior._pose_hand(rot, t_c, ids).vertices
        return A, rot, t_c, bps, target

    params = list(prior.coarse.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs_coarse)
    prior.coarse.train()
    for epoch in range(cfg.epochs_coarse):
        perm, total = torch.randperm(n, generator=gen), 0.0
        for i in range(0, n - 1, cfg.batch):
            idx = perm[i : i + cfg.batch]
            A, rot, t_c, bps, target = batch_targets(idx)
            mu, std = prior.coarse.encode(bps, rot[:, 0], t_c)
            z = mu + std * torch.randn_like(std)
            rot_p, t_p = prior.coarse.decode(z, bps)
            verts = prior._pose_hand(rot_p, t_p, ids).vertices
            rec = (verts - target).abs().sum(-1).mean() * 100  # cm
            kl = 0.5 * (mu.square() + std.square() - 2 * std.clamp_min(1e-6).log() - 1).sum(-1)
            wrist = (rot_p[:, 0] - rot[:, 0]).square().sum((-1, -2)).mean()
            loss = rec + cfg.kl_weight * kl.mean() + (rot_p - rot).square().mean()
            loss = loss + cfg.wrist_weight * wrist
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(rec.detach()) * len(idx)
        sched.step()
        if epoch % 10 == 0 or epoch == cfg.epochs_coarse - 1:
            log(f"  CoarseNet epoch {epoch}: vertex error {total / n:.2f} cm")
    prior.coarse.eval()

    opt = torch.optim.Adam(prior.refine.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs_refine)
    prior.refine.train()
    for epoch in range(cfg.epochs_refine):
        perm, total, rec_total = torch.randperm(n, generator=gen), 0.0, 0.0
        for i in range(0, n - 1, cfg.batch):
            idx = perm[i : i + cfg.batch]
            A, rot, t_c, bps, target = batch_targets(idx)
            objects = data["object"][idx]
            with torch.no_grad():  # start from what CoarseNet decodes near this grasp
                mu, std = prior.coarse.encode(bps, rot[:, 0], t_c)
                rot_cur, tr = prior.coarse.decode(mu + std * torch.randn_like(std), bps)
                full = prior._pose_hand(rot, t_c).vertices
                touching = codes_distance(codes, objects, full @ A.transpose(1, 2)) < cfg.contact_m
            pose6d, loss = rotmat_to_rot6d(rot_cur).flatten(1), 0.0
            for _ in range(cfg.refine_iters):
                pts = prior._pose_hand(rot_cur, tr, ids).vertices
                h2o = codes_distance(codes, objects, pts @ A.transpose(1, 2))
                pose6d, tr = prior.refine.step(h2o, pose6d, tr)
                rot_cur = rot6d_to_rotmat(pose6d.reshape(len(idx), -1, 6))
                verts = prior._pose_hand(rot_cur, tr).vertices
                sd = codes_distance(codes, objects, verts @ A.transpose(1, 2))
                rec = (verts[:, ids] - target).abs().sum(-1).mean() * 100
                pen = torch.relu(-sd).sum(-1).mean() * 100
                touch = (sd.abs() * touching).sum(-1) / touching.sum(-1).clamp_min(1)
                wrist = (rot_cur[:, 0] - rot[:, 0]).square().sum((-1, -2)).mean()
                loss = loss + rec + cfg.penetration_weight * pen + cfg.wrist_weight * wrist
                loss = loss + cfg.contact_weight * touch.mean() * 100
                rec_total += float(rec.detach()) * len(idx) / cfg.refine_iters
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) / cfg.refine_iters * len(idx)
        sched.step()
        if epoch % 4 == 0 or epoch == cfg.epochs_refine - 1:
            log(
                f"  RefineNet epoch {epoch}: loss {total / n:.2f}, vertex error "
                f"{rec_total / n:.2f} cm"
            )
    prior.refine.eval()
    return prior


def codes_distance(codes: list, objects: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """points (B, P, 3) of grasps on objects (B,) -> distances (B, P)."""
    out = torch.empty(points.shape[:2])
    for o in objects.unique():
        rows = objects == o
        out[rows] = codes[int(o)].distance(points[rows])
    return out


def train_grasp_prior(
    hand,
    cfg: GraspPriorTraining,
    net_cfg: GraspNetTraining,
    out_dir: Path,
    log=print,
    grasps_path: Path | None = None,
) -> Path:
    """Synthesize the grasp set (or reuse ``grasps_path``), train the networks, write
    ``anny_grasp_prior.pt`` and ``anny_grasps.pt`` (the training grasps) to ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if grasps_path is not None:
        log(f"reusing the grasp set {grasps_path}")
        data = load_torch_file(grasps_path)
    else:
        log(f"synthesizing grasps on {len(cfg.objects)} objects")
        data = synthesize_dataset(hand, cfg, log)
        torch.save(data, out_dir / "anny_grasps.pt")
    log(f"{len(data['object'])} grasps; encoding the objects")
    codes = []
    for name in data["object_names"]:
        mesh = load_object(name)
        codes.append(ObjectCode.build(mesh.vertices, mesh.faces))
    prior = make_grasp_prior(hand, net_cfg)
    train_grasp_networks(prior, data, codes, net_cfg, log)
    path = out_dir / GRASP_PRIOR_FILE.name
    save_grasp_prior(
        prior,
        path,
        seed=cfg.seed,
        objects=data["object_names"],
        stats=data["stats"],
        settings={"grasps": len(data["object"]), "networks": vars(net_cfg)},
    )
    log(f"done in {time.perf_counter() - t0:.0f} s: {path}")
    return path

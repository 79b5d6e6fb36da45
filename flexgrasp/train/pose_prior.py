"""`flexgrasp train pose-prior`: build the anny pose corpus and train the pose VAE and the
pose-ground prior on it, reproducibly from one seed.

Corpus = the posture families of :mod:`flexgrasp.train.pose_corpus` (rejection-sampled and
balanced) + the DeepMimic clips retargeted to anny (:mod:`flexgrasp.train.deepmimic`), both
passed through the same self-penetration and support checks. The floor orientation of each
kept pose (the stable resting plane) is the pose-ground prior's target; a second round adds
the VAE's own samples, their floors found by the same procedure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import roma
import torch

from flexgrasp.data import POSE_CORPUS_FILE, POSE_GROUND_FILE, POSE_PRIOR_FILE
from flexgrasp.models.base import joint_limits_of
from flexgrasp.models.pose_checks import PoseChecks, support_deficit, volume_centroid
from flexgrasp.priors.base import ground_orientation
from flexgrasp.priors.pose_ground import PoseGroundMLP
from flexgrasp.priors.vposer import PoseVAE
from flexgrasp.safe_files import load_torch_file
from flexgrasp.train.deepmimic import deepmimic_kinematics, retarget_to_anny
from flexgrasp.train.pose_corpus import (
    FAMILIES,
    balance,
    filter_poses,
    sample_family,
    stand_on_legs,
)


@dataclass
class PosePriorTraining:
    """Settings of ``flexgrasp train pose-prior`` (the shipped weights use the defaults)."""

    seed: int = 0
    per_family: int = 1200  # accepted poses per posture family
    batch: int = 256  # candidates per rejection round
    max_rounds: int = 40  # rounds per family before giving up on its quota
    use_mocap: bool = True
    retarget_iters: int = 300
    latent_dim: int = 32
    num_neurons: int = 512
    # 0.1: samples of N(0, I) blend the families less (balanced 47 -> 65 %; reconstruction 4.0
    # -> 6.4 deg per joint); 1.0 gained 2 points more for 12 deg
    kl_weight: float = 0.1
    vae_epochs: int = 300
    # penalties on poses decoded from N(0, I) (what the search and the users sample), every
    # ``sample_every`` steps from epoch ``sample_from_epoch`` on: squared intrusions (m^2)
    # into inner capsules, and the squared distance (m^2) of the centre of mass outside the
    # support polygon once the pose-ground prior orients the body on the floor
    penetration_weight: float = 1e4
    balance_weight: float = 0.0
    balance_margin_m: float = 0.02  # the centre of mass this far inside the support polygon
    sample_batch: int = 64
    sample_every: int = 4
    sample_from_epoch: int = 150
    # VAE samples whose floors (found as the corpus finds its poses', with the centre of
    # mass 1 cm inside the support) the pose-ground prior also learns in a second round: it
    # had only seen corpus poses, and 44 % of the samples fell over at its orientation
    augment_samples: int = 48000
    augment_margin_m: float = 0.01
    pgp_hidden: int = 256  # 64 underfits the samples' floors
    pgp_epochs: int = 600
    holdout: float = 0.1


def build_corpus(
    body, cfg: PosePriorTraining, log=print, checks: PoseChecks | None = None
) -> dict[str, torch.Tensor | list]:
    """Poses (N, 33, 3), pitch, roll, height (N,), family index (N,) and the family names."""
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    checks = checks or PoseChecks.for_anny(body)
    names = [f.name for f in FAMILIES]
    parts = {k: [] for k in ("pose", "pitch", "roll", "height", "family")}
    stats = {}

    def add(acc, family):
        parts["pose"].append(acc.pose)
        parts["pitch"].append(acc.pitch)
        parts["roll"].append(acc.roll)
        parts["height"].append(acc.height)
        parts["family"].append(torch.full((len(acc.pose),), family, dtype=torch.long))

    for fi, family in enumerate(FAMILIES):
        t0, got, tried = time.perf_counter(), 0, 0
        for _ in range(cfg.max_rounds):
            pose, flat, specs = sample_family(
                family, body.body_joint_names, body.limits, cfg.batch, rng
            )
            pose, orient = balance(checks, pose, flat, specs)
            acc = filter_poses(checks, pose, specs, orient)
            take = min(len(acc.pose), cfg.per_family - got)
            acc.pose, acc.pitch, acc.roll, acc.height = (
                x[:take] for x in (acc.pose, acc.pitch, acc.roll, acc.height)
            )
            add(acc, fi)
            got, tried = got + take, tried + cfg.batch
            if got >= cfg.per_family:
                break
        stats[family.name] = {"accepted": got, "candidates": tried}
        log(
            f"  {family.name}: {got} poses from {tried} candidates "
            f"({time.perf_counter() - t0:.0f} s)"
        )
    if cfg.use_mocap:
        t0 = time.perf_counter()
        pose = retarget_to_anny(body, deepmimic_kinematics(), cfg.retarget_iters)
        acc = stand_on_legs(checks, pose)
        names.append("mocap")
        add(acc, len(names) - 1)
        stats["mocap"] = {"accepted": len(acc.pose), "candidates": len(pose)}
        log(
            f"  mocap (DeepMimic, retargeted): {len(acc.pose)} of {len(pose)} frames kept "
            f"({time.perf_counter() - t0:.0f} s)"
        )
    corpus = {k: torch.cat(v) for k, v in parts.items()}
    corpus["family_names"] = names
    corpus["stats"] = stats
    return corpus


def split(n: int, holdout: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    k = max(1, int(round(holdout * n)))
    return perm[k:], perm[:k]


def train_pose_vae(
    poses: torch.Tensor,
    body,
    cfg: PosePriorTraining,
    checks: PoseChecks | None = None,
    log=print,
    pose_ground: PoseGroundMLP | None = None,
) -> PoseVAE:
    """Box-output VAE over anny's body joints: rotation-matrix reconstruction + KL, and
    penalties on poses decoded from N(0, I): self-penetration and, with ``pose_ground`` (the
    frozen pose-ground prior), balance on the floor (so that sampling stays plausible)."""
    torch.manual_seed(cfg.seed)
    limits = joint_limits_of(body, "the pose-prior training")
    model = PoseVAE(body.body_joint_names, cfg.latent_dim, cfg.num_neurons, "box", limits)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.vae_epochs)
    target = roma.rotvec_to_rotmat(poses)
    gen = torch.Generator().manual_seed(cfg.seed)
    penalize = checks is not None and (
        cfg.penetration_weight > 0 or (cfg.balance_weight > 0 and pose_ground is not None)
    )
    model.train()
    step = 0
    for epoch in range(cfg.vae_epochs):
        perm = torch.randperm(len(poses), generator=gen)
        total, sample_pen, sample_bal, sample_steps = 0.0, 0.0, 0.0, 0
        for i in range(0, len(poses), 256):
            idx = perm[i : i + 256]
            if len(idx) < 2:
                continue
            recon, mu, std = model(poses[idx])
            rec = (roma.rotvec_to_rotmat(recon) - target[idx]).square().sum((-1, -2, -3)).mean()
            kl = 0.5 * (mu.square() + std.square() - 2 * std.clamp_min(1e-6).log() - 1).sum(-1)
            loss = rec + cfg.kl_weight * kl.mean()
            step += 1
            if penalize and epoch >= cfg.sample_from_epoch and step % cfg.sample_every == 0:
                z = torch.randn(cfg.sample_batch, cfg.latent_dim, generator=gen)
                balance = cfg.balance_weight > 0
                pen, bal = sample_penalties(
                    model.decode(z), body, checks, pose_ground, cfg.balance_margin_m, balance
                )
                loss = loss + cfg.penetration_weight * pen.mean()
                if pose_ground is not None and balance:
                    loss = loss + cfg.balance_weight * bal.mean()
                sample_pen += float(pen.detach().mean())
                sample_bal += float(bal.detach().sqrt().mean())
                sample_steps += 1
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if epoch % 25 == 0 or epoch == cfg.vae_epochs - 1:
            extra = ""
            if sample_steps:
                extra = f", samples: intrusion {sample_pen / sample_steps:.2e} m^2"
                if cfg.balance_weight > 0:
                    extra += f", balance deficit {100 * sample_bal / sample_steps:.2f} cm"
            log(f"  VAE epoch {epoch}: loss {total / len(poses):.4f}{extra}")
    return model.eval().requires_grad_(False)


def sample_penalties(
    pose: torch.Tensor,
    body,
    checks: PoseChecks,
    pose_ground: PoseGroundMLP | None,
    balance_margin_m: float = 0.02,
    with_balance: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """pose (B, J, 3) -> (B,) squared intrusions (m^2) and (B,) balance penalty (m^2, zeros
    without ``pose_ground``), differentiable w.r.t. the pose. Balance, with the body oriented
    by the pose-ground prior and on the floor: the squared distance of the centre of mass
    (the true volume centroid: a cheaper linear stand-in was gamed by the decoder) outside
    the support polygon shrunk by ``balance_margin_m``, plus the squared height by which
    vertices other than the legs' come within 3 cm of the floor (else samples learn to
    sit and lie, whose wide support is no grasping posture). ``with_balance=False`` skips
    the balance (zeros) but still orients the body, so the intrusions stay the same."""
    orient = None
    if pose_ground is not None:
        g = pose_ground(pose)
        orient = ground_orientation(g.pitch, g.roll)
    out = body(pose, global_orient=orient)
    points = out.vertices[:, checks.vertex_ids]
    pen = checks.self_penetration_penalty(points, out.joints)
    if pose_ground is None or not with_balance:
        return pen, torch.zeros_like(pen)
    com = volume_centroid(out.vertices, checks.faces)
    floor = points[..., 2].amin(1, keepdim=True)
    height = points[..., 2] - floor
    points = torch.cat([points[..., :2], height[..., None]], -1)
    deficit = support_deficit(points, com, margin_m=balance_margin_m)
    legs = [checks.part_labels.index(f"{p}.{s}") for p in ("foot", "shank", "thigh") for s in "LR"]
    other = torch.as_tensor(~np.isin(checks.parts, legs))
    lift = torch.relu(0.03 - height[:, other]).amax(1)
    return pen, deficit.square() + lift.square()


def train_pose_ground(
    poses: torch.Tensor,
    pitch: torch.Tensor,
    roll: torch.Tensor,
    height: torch.Tensor,
    cfg: PosePriorTraining,
    log=print,
) -> PoseGroundMLP:
    """fc1/fc2 MLP regressing (pitch, roll, height) with a Huber loss (radians, metres)."""
    torch.manual_seed(cfg.seed)
    model = PoseGroundMLP(poses.shape[1], cfg.pgp_hidden)
    target = torch.stack([pitch, roll, height], -1).float()

    def predict(idx: torch.Tensor) -> torch.Tensor:
        g = model(poses[idx])
        return torch.stack([g.pitch, g.roll, g.height], -1)

    fit_huber(model, predict, target, cfg.pgp_epochs, 3e-3, cfg.seed + 1, log, "pose-ground", 100)
    return model.eval().requires_grad_(False)


def fit_huber(
    model: torch.nn.Module,
    predict,
    target: torch.Tensor,
    epochs: int,
    lr: float,
    seed: int,
    log=print,
    label: str = "fit",
    log_every: int = 100,
) -> None:
    """Adam (cosine schedule) on ``model``'s parameters against a Huber loss (delta 0.05:
    radians, metres) between ``predict(idx)`` (n, k) and ``target[idx]``, over shuffled batches
    of 256 of ``target``'s (N, k) rows, shuffled by ``seed``."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    gen = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        perm = torch.randperm(len(target), generator=gen)
        for i in range(0, len(target), 256):
            idx = perm[i : i + 256]
            loss = torch.nn.functional.huber_loss(predict(idx), target[idx], delta=0.05)
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
        if epoch % log_every == 0 or epoch == epochs - 1:
            log(f"  {label} epoch {epoch}: loss {float(loss.detach()):.5f}")


def balance_prior_samples(
    vae: PoseVAE,
    checks: PoseChecks,
    count: int,
    seed: int,
    margin_m: float = 0.0,
    log=print,
) -> dict[str, torch.Tensor]:
    """Decode ``count`` prior samples and find their floors as the corpus finds its mocap
    poses' (:func:`~flexgrasp.train.pose_corpus.stand_on_legs`): more (pose, floor) pairs for
    the pose-ground prior, on the poses the search actually visits (their floor is not known
    otherwise: they blend corpus poses). Samples that pass through themselves or come to rest
    on other parts than feet, shins and knees are left out.

    Returns pose (N, J, 3), pitch, roll (N,) radians, height (N,) metres."""
    gen = torch.Generator().manual_seed(seed + 2)
    parts = {k: [] for k in ("pose", "pitch", "roll", "height")}
    for i in range(0, count, 512):
        with torch.no_grad():
            pose = vae.decode(torch.randn(min(512, count - i), vae.latent_dim, generator=gen))
        acc = stand_on_legs(checks, pose, margin_m)
        for key in parts:
            parts[key].append(getattr(acc, key).float())
        log(f"  {min(i + 512, count)} samples: {sum(len(x) for x in parts['pose'])} stand")
    return {k: torch.cat(v) for k, v in parts.items()}


def train_pose_prior(
    body,
    cfg: PosePriorTraining,
    out_dir: Path,
    log=print,
    corpus_path: Path | None = None,
) -> dict[str, Path]:
    """Build the corpus (or reuse ``corpus_path``), train both priors, write them and the
    corpus to ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    checks = PoseChecks.for_anny(body)
    if corpus_path is not None:
        log(f"reusing the pose corpus {corpus_path}")
        corpus = load_torch_file(corpus_path)
        corpus["pose"] = corpus["pose"].float()
    else:
        log("building the pose corpus")
        corpus = build_corpus(body, cfg, log, checks)
    train_idx, test_idx = split(len(corpus["pose"]), cfg.holdout, cfg.seed)
    log(f"corpus: {len(corpus['pose'])} poses ({len(test_idx)} held out)")
    log("training the pose-ground prior")
    train = {k: corpus[k][train_idx] for k in ("pose", "pitch", "roll", "height")}
    pgp = train_pose_ground(train["pose"], train["pitch"], train["roll"], train["height"], cfg, log)
    log("training the pose VAE")
    vae = train_pose_vae(corpus["pose"][train_idx], body, cfg, checks, log, pose_ground=pgp)
    if cfg.augment_samples:
        log(f"standing {cfg.augment_samples} prior samples on the floor; pose-ground round 2")
        extra = balance_prior_samples(
            vae, checks, cfg.augment_samples, cfg.seed, cfg.augment_margin_m, log
        )
        both = {k: torch.cat([train[k].float(), extra[k].float()]) for k in train}
        pgp = train_pose_ground(both["pose"], both["pitch"], both["roll"], both["height"], cfg, log)
    meta = {
        "seed": cfg.seed,
        "settings": vars(cfg),
        "corpus_stats": corpus["stats"],
        "family_names": corpus["family_names"],
        "body": "anny",
        "phenotype": body.phenotype,
    }
    paths = {
        "pose_prior": out_dir / POSE_PRIOR_FILE.name,
        "pose_ground": out_dir / POSE_GROUND_FILE.name,
        "corpus": out_dir / POSE_CORPUS_FILE.name,
    }
    vae.to_file(paths["pose_prior"], **meta)
    pgp.to_file(paths["pose_ground"], **meta)
    # float16 poses (< 1e-3 rad error) keep the shipped corpus small
    torch.save(
        {**corpus, "pose": corpus["pose"].half(), "test_idx": test_idx, "train_idx": train_idx},
        paths["corpus"],
    )
    log(f"done in {time.perf_counter() - t0:.0f} s")
    return paths

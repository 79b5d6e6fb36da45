"""`flexgrasp eval pose-prior`: how plausible the embedded pose prior's samples are.

For samples of N(0, I) (1,000 by default): the share within the joint limits, free of
self-penetration, and statically balanced once the pose-ground prior orients the pelvis and
the body is lowered onto the floor (centre of mass over the support polygon of the vertices
near the floor, after settling by at most 10 degrees); which posture families they reach
(the family of the nearest corpus pose); and on the held-out corpus poses, the
reconstruction error and the pose-ground prior's error.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import roma
import torch

from flexgrasp.data import POSE_CORPUS_FILE, POSE_PRIOR_FILE
from flexgrasp.models.base import joint_limits_of
from flexgrasp.models.pose_checks import PoseChecks, find_support
from flexgrasp.priors import anny_pose_ground
from flexgrasp.priors.base import PoseGroundPrior, PosePrior, ground_orientation
from flexgrasp.priors.pose_ground import ShapeCorrectionMLP
from flexgrasp.priors.vposer import PoseVAE
from flexgrasp.safe_files import load_torch_file
from flexgrasp.viz.render import MeshItem, contact_sheet


def geodesic_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (degrees) between rotations given as axis-angle (..., 3)."""
    rel = roma.rotvec_to_rotmat(a).transpose(-1, -2) @ roma.rotvec_to_rotmat(b)
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    return torch.rad2deg(torch.arccos(cos))


def grounded(checks: PoseChecks, pose: torch.Tensor, pgp: PoseGroundPrior):
    """Checked points, joints and COM of poses oriented by the pose-ground prior and lowered
    onto the floor (z = 0)."""
    with torch.no_grad():
        g = pgp(pose)
        orient = ground_orientation(g.pitch, g.roll)
    points, joints, com = checks.pose(pose, global_orient=orient)
    dz = points[..., 2].amin(1)
    shift = torch.stack([torch.zeros_like(dz), torch.zeros_like(dz), -dz], -1)
    return points + shift[:, None], joints + shift[:, None], com + shift, orient


def balanced_on_floor(
    checks: PoseChecks, points, com, contact_band_m: float = 0.02, max_tilt_deg: float = 10.0
):
    """(B,) bool balanced, (B,) bool resting on feet, shins or knees only.

    Balanced: from the pose-ground prior's orientation the body settles on a stable resting
    plane (centre of mass over the support polygon of the contacts within ``contact_band_m``)
    by tipping at most ``max_tilt_deg`` (a prediction a degree off still stands; a pose that
    would fall over does not)."""
    legs = {"foot.L", "foot.R", "shank.L", "shank.R", "thigh.L", "thigh.R"}
    cos_max = np.cos(np.deg2rad(max_tilt_deg))
    bal, on_legs = [], []
    for i in range(len(points)):
        p, c = points[i].double().numpy(), com[i].double().numpy()
        support, contact = find_support(p, c, np.array([0.0, 0.0, -1.0]), contact_band_m)
        bal.append(bool(support.balanced and support.up[2] >= cos_max))
        on_legs.append(checks.contact_parts(contact) <= legs)
    return np.array(bal), np.array(on_legs)


def nearest_family(samples: torch.Tensor, corpus_pose: torch.Tensor, family: torch.Tensor):
    """Family index of each sample's nearest corpus pose (rotation-matrix distance)."""
    a = roma.rotvec_to_rotmat(samples).flatten(1)
    b = roma.rotvec_to_rotmat(corpus_pose.float()).flatten(1)
    out = []
    for i in range(0, len(a), 256):
        out.append(family[torch.cdist(a[i : i + 256], b).argmin(1)])
    return torch.cat(out)


def evaluate_pose_prior(
    body,
    out_dir: str | Path,
    prior: PosePrior | None = None,
    pgp: PoseGroundPrior | None = None,
    corpus_path: str | Path | None = None,
    samples: int = 1000,
    seed: int = 0,
    sheet_samples: int = 32,
    correction: ShapeCorrectionMLP | None = None,
) -> dict:
    """Write ``metrics.json`` and ``samples.png`` (a grid of samples standing on the floor)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    prior = prior or PoseVAE.from_file(POSE_PRIOR_FILE)
    # the search's own prior for this body: the shape correction applied off the mean adult
    pgp = anny_pose_ground(body.phenotype, pgp, correction)
    corpus = load_torch_file(corpus_path or POSE_CORPUS_FILE)
    checks = PoseChecks.for_anny(body)
    pose = prior.sample(samples, torch.Generator().manual_seed(seed))

    within = joint_limits_of(body, "the pose-prior evaluation").within(pose, tol_rad=1e-3)
    points, joints, com, orient = grounded(checks, pose, pgp)
    pen_free = checks.self_penetration_depth(points, joints) <= 0
    bal, on_legs = balanced_on_floor(checks, points, com)
    names = corpus["family_names"]
    fam = nearest_family(pose, corpus["pose"], corpus["family"])
    shares = {n: float((fam == k).float().mean()) for k, n in enumerate(names)}

    test = corpus["test_idx"]
    held = corpus["pose"][test].float()
    with torch.no_grad():
        mu, _ = prior.encode(held)
        recon = prior.decode(mu)
        g = pgp(held)
    rec_err = geodesic_deg(held, recon)  # (N, J)
    up_true = ground_orientation(corpus["pitch"][test].float(), corpus["roll"][test].float())
    up_pred = ground_orientation(g.pitch, g.roll)
    # the angle between the predicted and the true floor normals, in the body frame
    n_true = up_true.transpose(1, 2)[:, :, 2]
    n_pred = up_pred.transpose(1, 2)[:, :, 2]
    tilt_err = torch.rad2deg(torch.arccos((n_true * n_pred).sum(-1).clamp(-1, 1)))
    metrics = {
        "samples": samples,
        "seed": seed,
        "within_limits_share": float(within.float().mean()),
        "self_penetration_free_share": float(pen_free.float().mean()),
        "balanced_share": float(bal.mean()),
        "balanced_on_legs_share": float((bal & on_legs).mean()),
        "family_shares": shares,
        "reconstruction_error_deg": float(rec_err.mean()),
        "reconstruction_error_deg_p90": float(rec_err.mean(1).quantile(0.9)),
        "pgp_median_error_deg": float(tilt_err.median()),
        "pgp_pitch_median_error_deg": float(
            torch.rad2deg((g.pitch - corpus["pitch"][test]).abs()).median()
        ),
        "pgp_roll_median_error_deg": float(
            torch.rad2deg((g.roll - corpus["roll"][test]).abs()).median()
        ),
        "pgp_height_median_error_cm": float(
            100 * (g.height - corpus["height"][test]).abs().median()
        ),
        "held_out_poses": len(test),
        "contact_band_m": 0.02,
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))

    k = min(sheet_samples, samples)
    with torch.no_grad():
        out = body(pose[:k], global_orient=orient[:k])
    verts = (
        out.vertices
        - torch.stack([torch.zeros(k), torch.zeros(k), out.vertices[..., 2].amin(1)], -1)[:, None]
    )
    tiles, titles = [], []
    for i in range(k):
        color = (0.45, 0.62, 0.85) if bal[i] and pen_free[i] else (0.85, 0.45, 0.4)
        tiles.append([MeshItem(verts[i].numpy(), body.faces, color)])
        titles.append(f"{i}: {names[int(fam[i])]}")
    contact_sheet(tiles, out_dir / "samples.png", columns=8, titles=titles)
    return metrics

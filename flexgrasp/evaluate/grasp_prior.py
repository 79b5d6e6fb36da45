"""`flexgrasp eval grasp-prior`: quality of the grasp prior's grasps on held-out objects.

For each held-out object, grasps are decoded for ``directions`` approach directions spread
evenly over the sphere (random roll and latent, seeded). Metrics (per grasp, then over all):

- contact: some hand vertex within ``contact_m`` of the surface or inside it;
- penetration: the deepest hand vertex inside the object (exact signed distance); the
  volume of hand inside object (voxels of ``voxel_m`` inside both meshes);
- thumb opposition: the thumb pad and another digit's pad within ``contact_m``;
- direction error: the angle between the requested approach (alpha e_z) and the achieved one
  (the palm faces against it);
- diversity: mean pairwise vertex-to-vertex distance between the grasps of an object;
- hold rate: the object stays in the fixed hand under gravity in MuJoCo for 2 s.
"""

from __future__ import annotations

import json
from pathlib import Path

import igl
import numpy as np
import torch

from flexgrasp.data.objects import HELD_OUT_OBJECTS, contact_pieces, load_object
from flexgrasp.geometry.rotations import approach_frames
from flexgrasp.geometry.sampling import fibonacci_sphere
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.models.hand_regions import PALM_NORMAL_WRIST, HandRegions
from flexgrasp.models.mirror import MIRROR
from flexgrasp.physics import hold_test
from flexgrasp.priors.mirror import MirroredGraspPrior
from flexgrasp.viz.render import MeshItem, contact_sheet


def penetration_volume_cm3(hand_v, hand_f, obj_v, obj_f, voxel_m: float = 0.002) -> float:
    """Volume (cm^3) inside both the hand and the object, counted on a voxel lattice over the
    overlap of their bounding boxes (inside = winding number > 0.5)."""
    lo = np.maximum(hand_v.min(0), obj_v.min(0))
    hi = np.minimum(hand_v.max(0), obj_v.max(0))
    if (hi <= lo).any():
        return 0.0
    axes = [np.arange(lo[i], hi[i] + voxel_m, voxel_m) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = igl.fast_winding_number(obj_v, obj_f, grid) > 0.5
    if not inside.any():
        return 0.0
    wn = igl.fast_winding_number(hand_v, hand_f, grid[inside])
    return float((wn > 0.5).sum() * voxel_m**3 * 1e6)


def evaluate_grasp_prior(
    prior,
    out_dir: str | Path,
    objects: list[str] | None = None,
    directions: int = 32,
    seed: int = 0,
    contact_m: float = 0.002,
    hold: bool = True,
    hand_side: str = "right",
) -> dict:
    """Write ``metrics.json`` (and per-object figures) and ``grasps.png`` to ``out_dir``.

    hand_side: "right" (the prior itself) or "left" (its mirror image,
    :class:`~flexgrasp.priors.mirror.MirroredGraspPrior`)."""
    if hand_side not in ("right", "left"):
        raise ValueError(f"hand_side must be 'right' or 'left', got {hand_side!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    objects = objects or list(HELD_OUT_OBJECTS)
    palm_normal = PALM_NORMAL_WRIST
    right_hand = prior.hand
    if hand_side == "left":
        prior = MirroredGraspPrior(prior)
        palm_normal = torch.as_tensor(MIRROR, dtype=torch.float32) @ PALM_NORMAL_WRIST
    hand = prior.hand
    # vertex ids of the regions are the same on the mirror image (the right hand finds them)
    regions = HandRegions(right_hand)
    parts = right_hand.layer.skin_weights.argmax(1).numpy()
    gen = torch.Generator().manual_seed(seed)
    rows, tiles, titles, per_object = [], [], [], {}
    for name in objects:
        mesh = load_object(name)
        code = prior.prepare(mesh.vertices, mesh.faces)
        sdf = ExactSDF([mesh], margin_m=0.0)
        d = fibonacci_sphere(directions)
        alpha = approach_frames(d, 2 * np.pi * torch.rand(directions, generator=gen))
        z = torch.randn(directions, prior.latent_dim, generator=gen)
        with torch.no_grad():
            g = prior.decode(z, alpha, code)
        verts = g.vertices.numpy()
        sd = sdf.query(verts.reshape(-1, 3))[0].reshape(directions, -1)
        pads = np.stack([np.abs(sd[:, r.numpy()]).min(1) for r in regions.tips], 1)
        palm = (g.global_orient @ palm_normal).numpy()
        err = np.degrees(np.arccos(np.clip((-palm * d.numpy()).sum(-1), -1, 1)))
        pieces = [p.vertices for p in contact_pieces(name)]
        obj_v, obj_f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        obj_rows = []
        for i in range(directions):
            held, moved = hold_test(verts[i], parts, pieces) if hold else (False, float("nan"))
            obj_rows.append(
                {
                    "object": name,
                    "contact": bool(sd[i].min() <= contact_m),
                    "penetration_mm": float(max(0.0, -sd[i].min()) * 1000),
                    "penetration_volume_cm3": penetration_volume_cm3(
                        verts[i].astype(np.float64), hand.faces, obj_v, obj_f
                    )
                    if sd[i].min() < 0
                    else 0.0,
                    "thumb_opposition": bool(
                        pads[i, 0] <= contact_m and (pads[i, 1:] <= contact_m).any()
                    ),
                    "direction_error_deg": float(err[i]),
                    "held": bool(held),
                    "hold_displacement_m": moved,
                }
            )
        # mean pairwise vertex-to-vertex L2 distance between the object's grasps (cm)
        v = torch.tensor(verts)
        dist = (v[:, None] - v[None]).norm(dim=-1).mean(-1)
        iu = torch.triu_indices(directions, directions, 1)
        per_object[name] = {
            "diversity_cm": float(dist[iu[0], iu[1]].mean() * 100),
            "grasps": directions,
        }
        for key in ("contact", "thumb_opposition", "held"):
            per_object[name][f"{key}_share"] = float(np.mean([r[key] for r in obj_rows]))
        rows += obj_rows
        for i in range(2):
            tiles.append(
                [
                    MeshItem(mesh.vertices, mesh.faces, (0.9, 0.6, 0.3)),
                    MeshItem(verts[i], hand.faces, (0.5, 0.65, 0.9)),
                ]
            )
            titles.append(f"{name} {i}")
    pen = np.array([r["penetration_mm"] for r in rows])
    metrics = {
        "contact_share": float(np.mean([r["contact"] for r in rows])),
        "mean_penetration_mm": float(pen.mean()),
        "max_penetration_mm": float(pen.max()),
        "penetration_volume_cm3": float(np.mean([r["penetration_volume_cm3"] for r in rows])),
        "thumb_opposition_share": float(np.mean([r["thumb_opposition"] for r in rows])),
        "median_direction_error_deg": float(np.median([r["direction_error_deg"] for r in rows])),
        "diversity_cm": float(np.mean([o["diversity_cm"] for o in per_object.values()])),
        "hold_rate": float(np.mean([r["held"] for r in rows])) if hold else None,
        "objects": objects,
        "hand": hand_side,
        "directions": directions,
        "contact_m": contact_m,
        "seed": seed,
        "per_object": per_object,
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    with open(out_dir / "grasps.jsonl", "w") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
    contact_sheet(
        tiles, out_dir / "grasps.png", columns=8, titles=titles, elevation_deg=25, floor=False
    )
    return metrics

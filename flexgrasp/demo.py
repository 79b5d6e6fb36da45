"""The demo pipeline on the embedded defaults (grows with the project)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh

from flexgrasp.config import Config
from flexgrasp.models import load_body_model


def reaching_pose(body, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """A right-arm reach forward with random variety, clamped to the joint limits.

    Returns body_pose (1, Jb, 3) and right_hand_pose (1, Jh, 3), radians."""
    names = body.body_joint_names
    pose = 0.15 * torch.randn(1, len(names), 3, generator=generator)
    if "upperarm01.R" in names:  # anny: flex the right shoulder, bend the elbow a little
        pose[0, names.index("upperarm01.R"), 0] = 1.2
        pose[0, names.index("lowerarm01.R"), 0] = 0.4
    hand = 0.3 * torch.rand(1, len(body.hand_joint_names), 3, generator=generator)
    if hasattr(body, "limits"):
        pose = body.limits.clamp(pose)
        hand = body.hand_limits.clamp(hand)
    return pose, hand


def run_demo(cfg: Config, out: Path, seed: int = 0) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    body = load_body_model(cfg.models)
    hand_model = body.make_hand_model()
    gen = torch.Generator().manual_seed(seed)
    pose, hand_pose = reaching_pose(body, gen)
    with torch.no_grad():
        posed = body(pose, right_hand_pose=hand_pose)
        # stand on the floor: lowest vertex at z = 0
        lift = -posed.vertices[0, :, 2].min()
        transl = torch.tensor([[0.0, 0.0, float(lift)]])
        posed = body(pose, transl=transl, right_hand_pose=hand_pose)
        R, t = body.right_wrist_frame(posed)
        hand = hand_model(hand_pose, R, t)
    vs = body.vertex_sets
    gap = (posed.vertices[0, vs.right_hand] - hand.vertices[0, vs.hand_vertex_ids]).norm(dim=-1)
    away = np.setdiff1d(np.arange(len(vs.right_hand)), vs.wrist)
    verts = posed.vertices[0].numpy()
    body_path, hand_path = out / "body.ply", out / "hand.ply"
    trimesh.Trimesh(verts, body.faces, process=False).export(body_path)
    trimesh.Trimesh(hand.vertices[0].numpy(), hand_model.faces, process=False).export(hand_path)
    limits_ok = bool(body.limits.within(pose).item()) if hasattr(body, "limits") else None
    return {
        "backend": cfg.models.backend,
        "body_vertices": int(body.num_vertices),
        "body_faces": int(len(body.faces)),
        "height_m": round(float(verts[:, 2].max() - verts[:, 2].min()), 3),
        "ground_distance_cm": round(float(abs(verts[:, 2].min()) * 100), 4),
        "pose_within_joint_limits": limits_ok,
        "hand_body_gap_mm_max_away_from_wrist": round(float(gap[away].max() * 1000), 4),
        "subsampled_graph": f"{len(vs.subsampled.vertex_ids)} vertices, "
        f"{len(vs.subsampled.faces)} faces",
        "files": [str(body_path), str(hand_path), str(out / "summary.json")],
    }

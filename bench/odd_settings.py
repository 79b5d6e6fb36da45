"""Accepted but odd settings through a real search: every setting at the ends of its range
(``flexgrasp.config.BOUNDS``) and the combinations users reach for (no pruning, pruning past
the last iteration, all weights off, a single latent, the baselines at their smallest), each
a small FLEX search on the demo scene.

An outcome is ``ok`` (finite samples and metrics), ``infeasible`` (the reason is printed;
the result still holds finite samples) or ``CRASH`` (any exception, or a NaN in what came
back). The last line is JSON: {"settings": N, "ok": .., "infeasible": .., "crash": ..}.
Target (issue "hostile and broken input"): no crash.

Run alone: .venv/bin/python bench/odd_settings.py [--only 0,5,9]
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings

import numpy as np

from flexgrasp.config import Config
from flexgrasp.scene import DEMO_SCENE, load_scene
from flexgrasp.search import Models, grasp

BASE = [
    "search.latents=16",
    "search.iters=40",
    "search.prune_iters=[20]",
    "search.keep=4",
    "search.lr_drop_iter=30",
    "search.grasp_refine_from_iter=35",
    "search.ranking_draws=16",
    "search.cmaes_population=4",
    "search.cmaes_generations=2",
    "geometry.sdf_voxel_m=0.03",
]
ODD: list[list[str]] = [
    ["search.iters=0"],
    ["search.iters=1"],
    ["search.latents=1", "search.keep=1"],
    ["search.keep=16"],
    ["search.prune_iters=[]"],
    ["search.prune_iters=[0]"],
    ["search.prune_iters=[100000]"],
    ["search.prune_iters=[2,2,2]"],
    ["search.prune_iters=[1,2,3,4,5]", "search.keep=1"],
    ["search.lr_z=0", "search.lr_mlp=0"],
    ["search.lr_z=10", "search.lr_mlp=10"],
    ["search.lr_drop_iter=0"],
    ["search.lr_drop_factor=1e-6"],
    ["search.lr_drop_factor=1e6"],
    ["search.scale_pose_latent=0", "search.scale_transl=0", "search.scale_angle=0"],
    ["search.scale_pose_latent=1000", "search.scale_transl=1000", "search.scale_angle=1000"],
    ["search.scale_grasp_latent=1000"],
    ["search.grad_scale_transl=0", "search.grad_scale_pose_latent=0"],
    ["search.grad_scale_transl=1000", "search.grad_scale_pose_latent=1000"],
    [
        f"search.{w}=0"
        for w in (
            "w_hand_match",
            "w_obstacle",
            "w_gaze",
            "w_free_arm",
            "w_balance",
            "w_flat_feet",
            "w_effort",
        )
    ],
    ["search.w_obstacle=1e9"],
    ["search.w_hand_match=1e9"],
    ["search.w_effort=1e9", "search.w_balance=1e9"],
    ["search.wrist_weight=0"],
    ["search.wrist_weight=1000"],
    ["search.hand_match_vertices=0"],
    ["search.hand_match_vertices=1"],
    ["search.hand_match_vertices=100000"],
    ["search.grasp_refine_iters=0"],
    ["search.grasp_refine_iters=20", "search.iters=4"],
    ["search.grasp_refine_from_iter=0"],
    ["search.grasp_refine_from_iter=100000"],
    ["search.init_transl_radius_m=1e-6"],
    ["search.init_transl_radius_m=5", "search.init_min_distance_m=5"],
    ["search.init_min_distance_m=0"],
    ["search.init_yaw_spread_rad=0"],
    ["search.init_yaw_spread_rad=6.2832"],
    ["search.init_head_gain=0"],
    ["search.init_head_gain=10"],
    ["search.max_hand_residual_mm=1e-6"],
    ["search.max_hand_residual_mm=1000"],
    ["search.seed=4294967295"],
    ["search.z_dim=1", "search.hidden=1"],
    ["search.z_dim=4096", "search.hidden=8192", "search.latents=4", "search.keep=4"],
    ["search.method=ranking", "search.ranking_draws=1", "search.keep=1"],
    ["search.method=ranking", "search.keep=16", "search.ranking_draws=16"],
    ["search.method=cmaes", "search.cmaes_population=2", "search.cmaes_generations=1"],
    ["search.method=cmaes", "search.seed=4294967295"],
    ["eval.sigma=0.01"],
    ["eval.sigma=1e-12"],
    ["geometry.sdf_voxel_m=0.2"],
    ["geometry.sdf_voxel_m=0.0005", "geometry.sdf_max_voxels=1000"],
    ["geometry.sdf_padding_m=0"],
    ["geometry.sdf_padding_m=2"],
    ["geometry.sdf_refine_m=0"],
    ["geometry.sdf_refine_m=0.5"],
    ["geometry.obstacle_margin_m=0"],
    ["geometry.obstacle_margin_m=0.1"],
    ["models.subsample_vertices=16"],
    ["models.subsample_vertices=100000"],
    ["models.phenotype={height: 0.0, weight: 1.0}"],
    ["models.phenotype={age: 1.0, muscle: 0.0, gender: 1.0}"],
    ["search.ablation=no_grasp_opt"],
    ["search.ablation=no_posture", "search.iters=0"],
]


def _finite(result) -> bool:
    arrays = [result.vertices, *result.losses.values()] if len(result) else []
    if not all(np.isfinite(np.asarray(a)).all() for a in arrays):
        return False
    for k, v in result.metrics.items():
        if isinstance(v, float) and len(result) and not math.isfinite(v) and k != "reba_mean":
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", default=None, help="comma-separated case numbers")
    args = parser.parse_args()
    picks = range(len(ODD)) if args.only is None else [int(i) for i in args.only.split(",")]
    scene = load_scene(DEMO_SCENE)
    models_by_key: dict[str, Models] = {}
    counts = {"ok": 0, "infeasible": 0, "crash": 0}
    for i in picks:
        settings = ODD[i]
        t = time.perf_counter()
        try:
            cfg = Config().with_overrides(BASE + settings)
            key = json.dumps(cfg.to_dict()["models"], sort_keys=True)
            if key not in models_by_key:
                models_by_key[key] = Models.load(cfg)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = grasp(scene, cfg, models=models_by_key[key])
            if not _finite(result):
                outcome, said = "crash", "a NaN or inf in the samples or metrics"
            elif result.feasible:
                outcome, said = "ok", f"{len(result)} samples"
            else:
                outcome, said = "infeasible", f"{len(result)} samples; {result.reason}"
        except Exception as exc:  # noqa: BLE001 - what this bench looks for
            outcome, said = "crash", f"{type(exc).__name__}: {exc}"
        counts[outcome] += 1
        label = "CRASH" if outcome == "crash" else outcome
        print(
            f"{i:2d} {label:10s} {time.perf_counter() - t:5.1f} s  {' '.join(settings)}: "
            f"{said[:160]}",
            flush=True,
        )
    print(json.dumps({"settings": len(picks), **counts}))


if __name__ == "__main__":
    main()

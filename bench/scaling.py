"""Scaling benchmark: FLEX's seconds against the obstacles' face count and against the
number of candidates N.

Faces: the open bookcase of the real-furniture scene (bench/real_scene.py, 2,348 faces)
alone, each triangle split into 4**k (k = 0, 1, 3, 4, 5: 2.3k, 9.4k, 150k, 601k and 2.4M
faces, the same shape): ``prepare_s`` (object code, obstacle BVH and distance grid, checks)
and the seconds per iteration of the first phase (N = 500, before any pruning).
Candidates: the kitchen wall (36k faces), N = 32 ... 1,000, seconds per iteration.
Each point is a 30-iteration search without pruning; one process, the models loaded once.

Prints one line per point and, last, one JSON object {"faces": [...], "candidates": [...]}.
Run alone: .venv/bin/python bench/scaling.py [--iters 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import flexgrasp
from flexgrasp.config import Config
from flexgrasp.search import Models


def point(scene, models, cfg) -> dict:
    t = time.perf_counter()
    result = flexgrasp.grasp(scene, cfg, models=models)
    tm = result.info["timings"]
    return {
        "faces": sum(len(m.faces) for m in scene.obstacles),
        "latents": cfg.search.latents,
        "prepare_s": tm["prepare_s"],
        "s_per_iter": round(tm.get("search_s", float("nan")) / cfg.search.iters, 4),
        "total_s": round(time.perf_counter() - t, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--subdivisions", default="0,1,3,4,5")
    parser.add_argument("--latents", default="32,128,500,1000")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from real_scene import BOOKCASE, kitchen_wall

    base = Config().with_overrides([f"search.iters={args.iters}", "search.prune_iters=[]"])
    models = Models.load(base)
    faces, candidates = [], []
    for k in (int(x) for x in args.subdivisions.split(",")):
        scene = kitchen_wall(subdivide=k, pieces=(BOOKCASE,))
        faces.append(point(scene, models, base))
        print(json.dumps(faces[-1]), flush=True)
    scene = kitchen_wall()
    for n in (int(x) for x in args.latents.split(",")):
        cfg = base.with_overrides([f"search.latents={n}", f"search.keep={min(16, n)}"])
        candidates.append(point(scene, models, cfg))
        print(json.dumps(candidates[-1]), flush=True)
    print(json.dumps({"faces": faces, "candidates": candidates}))


if __name__ == "__main__":
    main()

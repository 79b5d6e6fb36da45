"""Batch benchmark: 8 jobs (the demo scene at seeds 0-7, small settings) through
``flexgrasp.batch.run_batch``, each way in a fresh output folder, in one run:

- ``in_process``: ``--workers 1`` without Ray (torch's own threads: both cores);
- ``ray_1``: a local Ray, 1 worker with 2 CPUs (2 torch threads): against ``in_process``, the
  cost of Ray itself (start, actor, shipping jobs and outcomes), per job;
- ``ray_1x1``: a local Ray, 1 worker with 1 CPU (1 torch thread): one worker's share;
- ``ray_2``: a local Ray, 2 workers with 1 CPU each;
- ``ray_2_kill``: as ``ray_2``, one worker killed with SIGKILL once the first job has ended
  (its second job was running): then every job must be in the index exactly once.

Each way's ``seconds`` includes starting Ray and loading the models in each worker, as a user
running a batch would see it. ``throughput_ratio_2_vs_1`` = ray_1x1 / ray_2 seconds (workers
of one CPU each); ``throughput_ratio_2_vs_in_process`` = in_process / ray_2 (against the
plain run, which already spreads its tensor work over both cores). ``ray_overhead_s`` =
(ray_1 - in_process) / jobs.

The last line is one JSON object {"jobs": 8, "throughput_ratio_2_vs_1": R,
"throughput_ratio_2_vs_in_process": R2, "ray_overhead_s": S, "lost": L, "duplicated": D,
"ways": {...}}. Targets (issue "dataset scale"): ratio >= 1.7 on this 2-core machine,
overhead <= 2 s per job, 0 lost, 0 duplicated.

Run alone (two CPU-heavy jobs distort each other): .venv/bin/python bench/batch.py
[--jobs 8] [--ways in_process,ray_1,ray_1x1,ray_2,ray_2_kill]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import tempfile
import time
from pathlib import Path

from flexgrasp.batch import Job, run_batch
from flexgrasp.config import Config
from flexgrasp.data import DEMO_SCENE

#: small settings: a job of ~10 s, so that starting Ray and loading the models in each worker
#: (~5 s each, once) do not hide how the jobs themselves scale
SMALL = [
    "search.latents=64",
    "search.iters=100",
    "search.prune_iters=[25,50]",
    "search.keep=8",
    "search.grasp_refine_from_iter=85",
    "search.lr_drop_iter=60",
    "geometry.sdf_voxel_m=0.015",
]
#: way -> (workers, ray, CPUs per worker, kill a worker)
WAYS = {
    "in_process": (1, None, 1.0, False),
    "ray_1": (1, "local", 2.0, False),
    "ray_1x1": (1, "local", 1.0, False),
    "ray_2": (2, "local", 1.0, False),
    "ray_2_kill": (2, "local", 1.0, True),
}


def run_way(name: str, jobs: list[Job], root: Path) -> dict:
    workers, ray, cpus, kill = WAYS[name]
    out = root / name
    killed: list[int] = []

    def progress(counts: dict) -> None:
        row = counts["row"]
        if kill and row is not None and not killed:
            os.kill(row["pid"], signal.SIGKILL)
            killed.append(row["pid"])

    cfg = Config().with_overrides(SMALL)
    t = time.perf_counter()
    summary = run_batch(jobs, out, cfg, workers, ray, cpus, progress)
    seconds = time.perf_counter() - t
    rows = [json.loads(x) for x in (out / "index.jsonl").read_text().splitlines()]
    ids = [r["job"] for r in rows]
    expected = {j.id for j in jobs}
    done = [r for r in rows if r["status"] in ("done", "infeasible")]
    folders = {p.name for p in (out / "results").iterdir() if not p.name.startswith(".")}
    return {
        "seconds": round(seconds, 2),
        "jobs_per_minute": round(60 * len(done) / seconds, 2),
        "failed": summary["failed"],
        "lost": len(expected - set(ids)) + len(expected - folders),
        "duplicated": len(ids) - len(set(ids)),
        "killed_pid": killed[0] if killed else None,
        "workers_seen": len({r["pid"] for r in rows}),
        "mean_job_s": round(sum(r["seconds"] for r in rows) / max(len(rows), 1), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--ways", default=",".join(WAYS))
    args = ap.parse_args()
    jobs = [Job(f"demo-seed{i}", scene=str(DEMO_SCENE), seed=i) for i in range(args.jobs)]
    ways = {}
    with tempfile.TemporaryDirectory(prefix="flexgrasp-bench-batch-") as tmp:
        for name in args.ways.split(","):
            ways[name] = run_way(name, jobs, Path(tmp))
            print(name, json.dumps(ways[name]), flush=True)

    def ratio(a: str, b: str) -> float | None:
        if a in ways and b in ways:
            return round(ways[a]["seconds"] / ways[b]["seconds"], 3)
        return None

    overhead = None
    if "ray_1" in ways and "in_process" in ways:
        overhead = round((ways["ray_1"]["seconds"] - ways["in_process"]["seconds"]) / args.jobs, 2)
    print(
        json.dumps(
            {
                "jobs": args.jobs,
                "throughput_ratio_2_vs_1": ratio("ray_1x1", "ray_2"),
                "throughput_ratio_2_vs_in_process": ratio("in_process", "ray_2"),
                "ray_overhead_s": overhead,
                "lost": sum(w["lost"] for w in ways.values()),
                "duplicated": sum(w["duplicated"] for w in ways.values()),
                "ways": ways,
            }
        )
    )


if __name__ == "__main__":
    main()

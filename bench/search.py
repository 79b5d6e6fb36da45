"""Search benchmark: FLEX on two scenes, at the paper's settings (N = 500 latents, 500
iterations, the best 16 kept) and with ``--preset fast``, with the embedded anny models and
priors:

- ``box``: the demo scene (a mug on a cupboard shelf; 8 boxes, 96 triangles);
- ``real``: a kitchen wall of three Sweet Home 3D furniture models (36,246 triangles, not
  watertight; bench/real_scene.py), a mug on an open bookcase shelf at 0.78 m.

Each (scene, settings) pair runs in its own process (so that its peak RSS is its own), the
models loaded before the clock starts, as a user generating many scenes would. Per pair:
``seconds_per_instance`` (preparing the scene, the search, posing and measuring the kept
samples), ``prepare_s`` (object code, obstacle distance grid, checks), ``peak_rss_mb``
(ru_maxrss of the process plus that of its largest helper process, ``helper_peak_rss_mb``:
the search's steps are shared with forks of it, ``search.step_processes``),
``cpu_utilisation`` (CPU time of the process and its helpers / wall time of the instance:
2.0 is both cores busy), ``machine_gflops`` (the machine's matrix-product speed just
before the case: :func:`machine_gflops`), ``instructions_g`` (billions of user-space
instructions an instance retires, summed over the threads: :class:`timing.Instructions`; the
same code gives the same count to ~0.1 % however fast the machine runs, so it compares code
across runs where seconds swing 2-4x) and the quality metrics of result.json.

The last line is one JSON object {"box": {...}, "real": {...}, "fast_box": {...},
"fast_real": {...}, "real_over_box": R}. Targets on the 2-core CPU (issue "speed on real
furniture"): <= 25 s per instance at the paper's settings on both scenes, <= 8 s with
``fast``, preparation <= 5 s, CPU utilisation >= 1.6, peak RSS <= 2,048 MB.

Run alone (two CPU-heavy jobs distort each other): .venv/bin/python bench/search.py
[--runs 1] [--only box,real,fast_box,fast_real] [--set search.iters=300 ...]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

from timing import Instructions, median_ms  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
CASES = {
    "box": ("box", None),
    "real": ("real", None),
    "fast_box": ("box", "fast"),
    "fast_real": ("real", "fast"),
}


def _scene(name: str):
    import flexgrasp
    from flexgrasp.data import DEMO_SCENE

    if name == "box":
        return flexgrasp.load_scene(DEMO_SCENE)
    sys.path.insert(0, str(HERE))
    from real_scene import kitchen_wall

    return kitchen_wall()


def machine_gflops() -> float:
    """The machine's matrix-product throughput now (GFLOP/s, :func:`timing.median_ms`): the
    search's widest product, 500 x 1,040 by 1,040 x 512 (CoarseNet's first layers at the
    paper's N). This machine's speed swings 2-3x within an hour; the figure says how fast it
    was for a case."""
    import torch

    a, b = torch.randn(500, 1040), torch.randn(1040, 512)
    return round(2 * 500 * 1040 * 512 / median_ms(lambda: a @ b) / 1e6, 1)


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its ended children (the search's helper
    processes, joined when a search ends)."""
    own, ended = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + ended.ru_utime + ended.ru_stime


def _peak_rss_kb(who: int) -> int:
    """Peak resident set (kB) of this process (RUSAGE_SELF) or of its largest ended child
    (RUSAGE_CHILDREN)."""
    return resource.getrusage(who).ru_maxrss


def run_case(scene_name: str, preset: str | None, runs: int, overrides: list[str]) -> dict:
    """One (scene, settings) pair in this process -> its figures."""
    # platform.processor() runs `uname -p` in a child once and caches it (Warp asks while the
    # models load): asked now, while this process is small, the children's peak RSS is the
    # search's helpers' rather than a fork of the loaded models
    platform.processor()
    import flexgrasp
    from flexgrasp.config import Config
    from flexgrasp.geometry.warp_kernels import start_split_threads
    from flexgrasp.search import Models

    cfg = Config()
    if preset:
        cfg = cfg.with_preset(preset)
    cfg = cfg.with_overrides(overrides)
    models = Models.load(cfg)
    scene = _scene(scene_name)
    gflops = machine_gflops()
    # the threads that split Warp's launches start on first use: now, to be counted
    start_split_threads()
    counter = Instructions()
    seconds, prepare, cpu, metrics, instructions = [], [], [], [], []
    for run in range(runs):
        cfg.search.seed = run
        t, c = time.perf_counter(), _cpu_seconds()
        counter.start()
        result = flexgrasp.grasp(scene, cfg, models=models)
        wall = time.perf_counter() - t
        instructions.append(counter.stop() / 1e9)
        seconds.append(wall)
        cpu.append((_cpu_seconds() - c) / wall)
        prepare.append(result.info["timings"]["prepare_s"])
        metrics.append({k: v for k, v in result.metrics.items() if k not in ("samples",)})
        tm = result.info["timings"]
        print(
            f"  {scene_name} {preset or 'paper'} run {run}: {wall:.1f} s (prepare "
            f"{tm['prepare_s']:.1f}, search {tm['search_s']:.1f}, finalize "
            f"{tm['finalize_s']:.1f}), cpu {cpu[-1]:.2f}, {instructions[-1]:.1f} G "
            f"instructions; hands "
            f"{result.metrics['hand_match_mm']:.1f} mm, contact "
            f"{result.metrics['obj_contact_pct']:.2f} %, obstacle "
            f"{result.metrics['obst_penet_pct']:.2f} %, plausible "
            f"{result.metrics['plausible_pct']:.0f} %",
            file=sys.stderr,
        )
    mean = {k: round(sum(m[k] for m in metrics) / len(metrics), 3) for k in metrics[0]}
    helper_kb = _peak_rss_kb(resource.RUSAGE_CHILDREN)
    return {
        "seconds_per_instance": round(sum(seconds) / runs, 2),
        "prepare_s": round(sum(prepare) / runs, 2),
        # this process's peak plus its largest helper's (search.step_processes; an upper
        # bound: a helper's RSS counts the pages it shares with this process)
        "peak_rss_mb": round((_peak_rss_kb(resource.RUSAGE_SELF) + helper_kb) / 1024, 1),
        "helper_peak_rss_mb": round(helper_kb / 1024, 1),
        "cpu_utilisation": round(sum(cpu) / runs, 2),
        "obstacle_faces": sum(len(m.faces) for m in scene.obstacles),
        "machine_gflops": gflops,
        # the work itself, whatever the machine's speed (None: no perf events here)
        "instructions_g": round(sum(instructions) / runs, 2) if counter.available else None,
        "uncounted_threads": counter.new_threads,
        "metrics": mean,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--only", default=",".join(CASES))
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--case", help=argparse.SUPPRESS)  # internal: one case, JSON out
    args = parser.parse_args()
    if args.case:
        scene_name, preset = CASES[args.case]
        print(json.dumps(run_case(scene_name, preset, args.runs, args.set)))
        return
    out: dict = {}
    for case in args.only.split(","):
        if case not in CASES:
            parser.error(f"unknown case '{case}'; known: {list(CASES)}")
        cmd = [sys.executable, __file__, "--case", case, "--runs", str(args.runs)]
        cmd += [f"--set={s}" for s in args.set]
        done = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True)
        out[case] = json.loads(done.stdout.strip().splitlines()[-1])
        r = out[case]
        m = r["metrics"]
        print(
            f"{case:>9}: {r['seconds_per_instance']:6.1f} s per instance (prepare "
            f"{r['prepare_s']:.1f} s), cpu {r['cpu_utilisation']:.2f} of 2, peak RSS "
            f"{r['peak_rss_mb']:.0f} MB; {r['obstacle_faces']:,} faces; machine "
            f"{r['machine_gflops']:.0f} GFLOP/s, {r['instructions_g'] or float('nan'):.1f} G "
            f"instructions; hands "
            f"{m['hand_match_mm']:.1f} mm, contact {m['obj_contact_pct']:.2f} %, object "
            f"{m['obj_penet_pct']:.2f} %, obstacle {m['obst_penet_pct']:.2f} %, plausible "
            f"{m['plausible_pct']:.0f} %",
            flush=True,
        )
    if "box" in out and "real" in out:
        out["real_over_box"] = round(
            out["real"]["seconds_per_instance"] / out["box"]["seconds_per_instance"], 2
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()

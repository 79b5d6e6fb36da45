"""Where a search step's time goes: one FLEX search (one scene, one preset, seed 0), its steps
timed by batch size, and a window of steps of one batch size profiled by region.

Per batch size (candidates, RefineNet passes, all vertices or the subset): the steps, the
median and summed milliseconds. For the window (``--steps`` steps of ``--rows`` candidates
without RefineNet, after ``--skip`` of them, on one torch thread as the split's processes
step; of a split step, this process's rows only): per region of the forward pass (the pose
prior, the grasp prior and its CoarseNet, hand model and object distances, the body, the
obstacle reads, the posture terms and the balance term, the connectivity term...) the
milliseconds and operator events a step, and the backward's nodes by kind. A step of 32
candidates or fewer is mostly fixed cost (the README, "Benchmarks", session 34): this says
which operations it is made of.

The regions are marked by wrapping the search's functions with
``torch.profiler.record_function`` in this process only; the profiler's own cost inflates
every figure, so compare regions with each other, not with the step times of other runs.
The last line is one JSON object {"steps": {...}, "regions": {...}, "backward": {...}}.

Run alone (two CPU-heavy jobs distort each other): .venv/bin/python bench/step_profile.py
[--scene box|real] [--preset fast|paper] [--rows 32] [--steps 30] [--skip 10] [--set K=V]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import statistics
import time

from search import _scene  # bench/ is on sys.path when run as a script

#: the labels of the marked regions (:func:`_mark`)
REGIONS: set[str] = set()


def _mark(owner, name: str, label: str) -> None:
    """``owner.name`` (a function or method) run inside ``record_function(label)``."""
    import torch

    REGIONS.add(label)
    inner = getattr(owner, name)

    @functools.wraps(inner)
    def marked(*args, **kwargs):
        with torch.profiler.record_function(label):
            return inner(*args, **kwargs)

    setattr(owner, name, marked)


def _count(event) -> int:
    """The profiler event and all the events below it."""
    return 1 + sum(_count(child) for child in event.cpu_children)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scene", choices=("box", "real"), default="real")
    parser.add_argument("--preset", choices=("fast", "paper"), default="fast")
    parser.add_argument("--rows", type=int, default=32, help="candidates of the profiled steps")
    parser.add_argument("--steps", type=int, default=30, help="steps profiled")
    parser.add_argument("--skip", type=int, default=10, help="steps of that size before them")
    parser.add_argument("--set", action="append", default=[], help="a setting, as in the CLI")
    args = parser.parse_args()

    import torch

    import flexgrasp
    from flexgrasp.config import Config
    from flexgrasp.priors.grabnet import ObjectCode
    from flexgrasp.search import Models, split
    from flexgrasp.search import problem as problem_module

    cfg = Config().with_preset(args.preset).with_overrides(args.set)
    models = Models.load(cfg)
    scene = _scene(args.scene)

    P = problem_module.GraspProblem
    for name in ("_posture_terms", "_take_rows", "obstacle_sd"):
        _mark(P, name, name.strip("_"))
    for name in ("balance_loss", "obstacle_connectivity_loss", "hand_match_loss", "gaze_loss"):
        _mark(problem_module, name, name)
    prior = models.grasp_prior
    _mark(type(models.pose_prior), "decode", "pose prior")
    _mark(type(prior), "decode", "grasp prior")
    _mark(type(prior.coarse), "decode", "grasp prior: CoarseNet")
    _mark(type(prior.hand), "forward", "grasp prior: hand model")
    _mark(ObjectCode, "distance", "grasp prior: object distances")
    _mark(type(models.body), "forward", "body")
    if models.ground_prior is not None:
        _mark(type(models.ground_prior), "forward", "pose-ground prior")

    steps: dict[str, list[float]] = collections.defaultdict(list)
    window = {"seen": 0, "profile": None, "threads": None, "open": False}
    out: dict = {}
    step_of = split.StepSplit.step

    def step(self, index, c, refine, full):
        profiled = len(c) == args.rows and refine == 0
        if profiled:
            window["seen"] += 1
            if window["seen"] == args.skip + 1:
                window["threads"] = torch.get_num_threads()
                torch.set_num_threads(1)
                window["profile"] = torch.profiler.profile(
                    activities=[torch.profiler.ProfilerActivity.CPU]
                )
                window["profile"].__enter__()
                window["open"] = True
        t = time.perf_counter()
        result = step_of(self, index, c, refine, full)
        steps[f"{len(c)} candidates, refine {refine}, full {full}"].append(time.perf_counter() - t)
        if profiled and window["seen"] == args.skip + args.steps:
            close()
            out.update(_summary(window["profile"].events(), args.steps))
        return result

    def close() -> None:
        window["profile"].__exit__(None, None, None)
        window["open"] = False
        torch.set_num_threads(window["threads"])

    split.StepSplit.step = step
    result = flexgrasp.grasp(scene, cfg, models=models)
    if window["open"]:  # the search ended inside the window: fewer such steps than asked
        close()
    timings = result.info["timings"]
    print(
        f"{args.scene}, {args.preset}: {timings['total_s']:.1f} s (prepare "
        f"{timings['prepare_s']:.1f}, search {timings['search_s']:.1f}, finalize "
        f"{timings['finalize_s']:.1f})"
    )
    out["steps"] = {
        key: {
            "steps": len(v),
            "median_ms": round(1000 * statistics.median(v), 1),
            "sum_s": round(sum(v), 2),
        }
        for key, v in steps.items()
    }
    for key, row in out["steps"].items():
        print(
            f"  {key:40s} {row['steps']:4d} steps, median {row['median_ms']:6.1f} ms, "
            f"{row['sum_s']:6.2f} s in all"
        )
    if "regions" not in out:
        print(
            f"  fewer than {args.skip + args.steps} steps of {args.rows} candidates without "
            "RefineNet: nothing profiled"
        )
    else:
        print(f"  {args.steps} steps of {args.rows} candidates, one thread, a step:")
        for label, row in out["regions"].items():
            print(f"    {label:34s} {row['ms']:7.2f} ms {row['events']:7.0f} events")
        for label, row in list(out["backward"].items())[:12]:
            print(f"    backward: {label:34s} {row['ms']:7.2f} ms {row['nodes']:5.1f} nodes")
    print(json.dumps(out))


def _summary(events, steps: int) -> dict:
    """Per-step milliseconds and operator events by marked region (:data:`REGIONS`), and
    the backward's nodes by kind, from the profiler's events of ``steps`` steps."""
    backward_node = "autograd::engine::evaluate_function: "
    regions: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    backward: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    for e in events:
        ms = e.cpu_time_total / 1e3
        if e.name in REGIONS:
            regions[e.name][0] += ms
            regions[e.name][1] += _count(e) - 1
        if e.cpu_parent is not None:
            continue
        if e.name.startswith(backward_node):
            kind = e.name[len(backward_node) :]
            backward[kind][0] += ms
            backward[kind][1] += 1
            regions["(the backward: all its nodes)"][0] += ms
            regions["(the backward: all its nodes)"][1] += 1
        elif not e.name.startswith(("Optimizer.", "autograd::")):
            regions["(the forward: everything)"][0] += ms
            regions["(the forward: everything)"][1] += _count(e)

    def per_step(table: dict, unit: str) -> dict:
        ranked = sorted(table.items(), key=lambda kv: -kv[1][0])
        return {k: {"ms": round(v[0] / steps, 2), unit: round(v[1] / steps, 1)} for k, v in ranked}

    return {"regions": per_step(regions, "events"), "backward": per_step(backward, "nodes")}


if __name__ == "__main__":
    main()

"""``kill -9`` at random moments of ``flexgrasp grasp`` and ``flexgrasp eval bench``: what is
left on disk must be a complete result or nothing, and a rerun must finish with every
instance's row exactly once.

- grasp: the demo scene at small settings; each round (every other one after deleting the
  output folder, the others over the result left before) starts the command, kills it
  (SIGKILL) at a uniformly random moment of its measured duration, then checks the
  folder: absent, or result.json and result.npz of one run (same sample count, every mesh
  the JSON lists present).
- eval: ``--limit 3`` instances of a built benchmark; killed at random moments, rerun after
  each kill into the same folder; at the end rows.jsonl must list each instance once and
  every row must be complete.

The last line is JSON: {"grasp_kills": N, "grasp_bad": .., "eval_kills": .., "eval_bad": ..}.
Target (issue "hostile and broken input"): no bad outcome.

Run alone: .venv/bin/python bench/kill_nine.py [--rounds 8] [--bench out/bench]
(build the benchmark first: flexgrasp bench build --out out/bench)
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SMALL = [
    "--latents",
    "16",
    "--iters",
    "30",
    "--samples",
    "4",
    "--set",
    "search.prune_iters=[15]",
    "--set",
    "search.lr_drop_iter=20",
    "--set",
    "search.grasp_refine_from_iter=25",
]


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "flexgrasp.cli", *args]


def _complete(cmd: list[str]) -> None:
    """Run ``cmd`` to its end: done (0) or infeasible at these small settings (1)."""
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode not in (0, 1):
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout}{done.stderr}")


def _run_and_kill(cmd: list[str], after_s: float) -> bool:
    """Start ``cmd``, SIGKILL it after ``after_s``; True if it had finished by then."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc.wait(timeout=after_s)
        return True
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        return False


def _grasp_folder_problem(out: Path) -> str | None:
    """None when ``out`` is absent or one whole result; else what is wrong."""
    partials = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    if not out.exists():
        return None  # leftovers of a killed save are cleaned by the next save
    names = {p.name for p in out.iterdir()}
    if not {"result.json", "result.npz"} <= names:
        return f"incomplete folder: {sorted(names)} (partials {partials})"
    info = json.loads((out / "result.json").read_text())
    with np.load(out / "result.npz") as data:
        count = len(data["vertices"]) if "vertices" in data.files else 0
    if len(info.get("samples", [])) != count:
        return f"result.json lists {len(info.get('samples', []))} samples, result.npz {count}"
    missing = [f"sample_{i:02d}.ply" for i in range(count) if f"sample_{i:02d}.ply" not in names]
    return f"missing {missing}" if missing else None


def grasp_rounds(rounds: int, rng: np.random.Generator, work: Path) -> tuple[int, list[str]]:
    out = work / "grasp_out"
    cmd = _command("demo", "--out", str(out), *SMALL)
    t = time.perf_counter()
    _complete(cmd)
    full = time.perf_counter() - t
    print(f"grasp: a whole run takes {full:.1f} s", flush=True)
    bad, kills = [], 0
    for r in range(rounds):
        if r % 2 == 0:  # odd rounds replace the result an earlier round left
            shutil.rmtree(out, ignore_errors=True)
        after = float(rng.uniform(0.5, full))
        finished = _run_and_kill(cmd, after)
        kills += not finished
        problem = _grasp_folder_problem(out)
        print(f"  round {r}: killed at {after:.1f} s -> {problem or 'ok'}", flush=True)
        if problem:
            bad.append(f"round {r} at {after:.1f} s: {problem}")
    # a rerun over whatever the last kill left completes
    _complete(cmd)
    if problem := _grasp_folder_problem(out):
        bad.append(f"rerun: {problem}")
    return kills, bad


def eval_rounds(
    rounds: int, rng: np.random.Generator, work: Path, bench: Path
) -> tuple[int, list[str]]:
    out = work / "eval_out"
    cmd = _command("eval", "bench", str(bench), "--out", str(out), "--limit", "3", *SMALL)
    t = time.perf_counter()
    _complete(cmd)
    full = time.perf_counter() - t
    keys = [json.loads(line)["key"] for line in (out / "rows.jsonl").read_text().splitlines()]
    print(f"eval: a whole run of {len(keys)} instances takes {full:.1f} s", flush=True)
    shutil.rmtree(out)
    kills = 0
    for r in range(rounds):
        after = float(rng.uniform(0.5, full))
        finished = _run_and_kill(cmd, after)
        kills += not finished
        done = sorted(p.stem for p in (out / "rows").glob("*.json")) if out.exists() else []
        print(f"  round {r}: killed at {after:.1f} s, {len(done)} rows kept", flush=True)
        if finished or len(done) == len(keys):  # start the next round from nothing
            shutil.rmtree(out)
    _complete(cmd)
    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    bad = []
    if sorted(r["key"] for r in rows) != sorted(keys):
        bad.append(f"rows.jsonl holds {[r['key'] for r in rows]}, expected each of {keys} once")
    for row in rows:
        if row.get("interrupted") or "metrics" not in row:
            bad.append(f"{row['key']}: an incomplete row")
    return kills, bad


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--bench", type=Path, default=Path("out/bench"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not (args.bench / "dset_info.npz").is_file():
        sys.exit(f"{args.bench}: no benchmark; build one: flexgrasp bench build --out {args.bench}")
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        g_kills, g_bad = grasp_rounds(args.rounds, rng, work)
        e_kills, e_bad = eval_rounds(args.rounds, rng, work, args.bench)
    for line in g_bad + e_bad:
        print("BAD", line)
    print(
        json.dumps(
            {
                "grasp_kills": g_kills,
                "grasp_bad": len(g_bad),
                "eval_kills": e_kills,
                "eval_bad": len(e_bad),
            }
        )
    )


if __name__ == "__main__":
    main()

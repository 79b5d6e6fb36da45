"""Running a batch: the index of finished jobs, what a rerun skips, the pool of workers.

Output folder::

    DIR/batch.json            the base configuration (a rerun with another is refused)
    DIR/results/<job>/        each job's result folder (as ``flexgrasp grasp`` writes it)
    DIR/index/<job>.json      each job's row, written whole once the job has ended
    DIR/index.jsonl           every row of the batch, in job order (rewritten as jobs end)

A row: ``job``, ``status`` (``done``, ``infeasible`` or ``failed``), the job's ``scene`` or
``bench`` / ``key``, ``seed``, ``options``, ``result`` (the folder, relative to DIR),
``feasible``, ``reason``, ``samples``, ``metrics``, ``timings``, ``host``, ``pid``,
``seconds`` and ``error``. Only the driver writes rows, one per job, so a job run twice
(its worker was killed and Ray ran it again) is still recorded once. A rerun skips the jobs
whose row is ``done`` or ``infeasible`` and runs the failed and missing ones again.
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from flexgrasp.batch.jobs import BatchError, Job, WorkerState, run_job
from flexgrasp.config import Config
from flexgrasp.pool import Outcome, WorkerPool

#: rows a rerun does not run again
FINISHED = ("done", "infeasible")

Progress = Callable[[dict], None]


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def claim_folder(out: Path, cfg: Config) -> None:
    """``out/batch.json`` records the base configuration; a rerun with another is refused
    (its rows would describe two configurations), naming what differs."""
    mine = cfg.to_flat_dict()
    path = out / "batch.json"
    if path.is_file():
        theirs = json.loads(path.read_text()).get("config", {})
        diff = [
            f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}"
            for k in sorted(set(theirs) | set(mine))
            if theirs.get(k) != mine.get(k)
        ]
        if diff:
            raise BatchError(
                f"{out} holds a batch of another configuration ({'; '.join(diff[:6])}); give "
                "this batch its own --out folder, or set per-job options in a JSONL file"
            )
        return
    _write_atomic(path, json.dumps({"config": mine}, indent=1))


def read_rows(out: Path, jobs: list[Job]) -> dict[str, dict]:
    """The rows already in ``out/index`` for these jobs (a half-written row is never there:
    rows are renamed into place)."""
    rows = {}
    for job in jobs:
        path = out / "index" / f"{job.id}.json"
        if path.is_file():
            rows[job.id] = json.loads(path.read_text())
    return rows


def _row(job: Job, outcome: Outcome) -> dict:
    value = outcome.value or {}
    status = outcome.status
    if status == "done" and not value.get("feasible", True):
        status = "infeasible"
    return {
        "job": job.id,
        "status": status,
        "scene": job.scene,
        "bench": job.bench,
        "key": job.key,
        "seed": job.seed,
        "options": job.options,
        "result": f"results/{job.id}" if outcome.status == "done" else None,
        "feasible": value.get("feasible"),
        "reason": value.get("reason"),
        "samples": value.get("samples", 0),
        "metrics": value.get("metrics", {}),
        "timings": value.get("timings", {}),
        "host": outcome.host,
        "pid": outcome.pid,
        "seconds": outcome.seconds,
        "error": outcome.error,
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def write_index(out: Path, jobs: list[Job], rows: dict[str, dict] | None = None) -> list[dict]:
    """``out/index.jsonl`` from the rows of ``jobs`` (read from ``out/index`` when not
    given), in job order; returns the rows."""
    rows = read_rows(out, jobs) if rows is None else rows
    ordered = [rows[j.id] for j in jobs if j.id in rows]
    _write_atomic(out / "index.jsonl", "".join(json.dumps(r) + "\n" for r in ordered))
    return ordered


def run_batch(
    jobs: list[Job],
    out: str | Path,
    cfg: Config,
    workers: int = 1,
    ray: str | None = None,
    cpus_per_worker: float = 1.0,
    progress: Progress | None = None,
    retries: int = 3,
) -> dict:
    """Run the jobs not finished in ``out`` (module docstring) on ``workers`` workers
    (:class:`~flexgrasp.pool.WorkerPool`: ``ray`` None runs in this process); returns the
    summary: jobs, done, infeasible, failed, skipped, seconds, jobs_per_minute.

    Every job's options are checked before any worker starts. ``progress`` is called with
    the counts (total, done, failed, infeasible, running, skipped) and the last ``row``
    after each job. Ctrl-C raises ``KeyboardInterrupt`` with the rows so far kept."""
    cfg.check()
    for job in jobs:  # a bad option is the user's to fix before anything runs
        job.config(cfg)
    out = Path(out)
    (out / "index").mkdir(parents=True, exist_ok=True)
    (out / "results").mkdir(exist_ok=True)
    claim_folder(out, cfg)
    rows = read_rows(out, jobs)
    todo = [j for j in jobs if rows.get(j.id, {}).get("status") not in FINISHED]
    by_id = {j.id: j for j in jobs}
    counts = {
        "total": len(jobs),
        "done": 0,
        "failed": 0,
        "infeasible": 0,
        "running": 0,
        "skipped": len(jobs) - len(todo),
    }
    if progress:
        progress({**counts, "row": None})
    t0 = time.perf_counter()
    gpus = 1.0 if cfg.models.device.startswith("cuda") and ray is not None else 0.0
    pool = WorkerPool(
        functools.partial(WorkerState, cfg.to_dict()),
        workers=workers,
        ray=ray,
        cpus=cpus_per_worker,
        gpus=gpus,
        retries=retries,
    )
    payloads = [(j.id, {"job": j.to_dict(), "out": str(out.resolve())}) for j in todo]
    written = time.perf_counter()
    try:
        with pool:
            for outcome in pool.map(run_job, payloads):
                row = rows[outcome.job] = _row(by_id[outcome.job], outcome)
                _write_atomic(out / "index" / f"{outcome.job}.json", json.dumps(row))
                counts[row["status"]] += 1
                counts["running"] = pool.running
                if time.perf_counter() - written > 10:  # the index of a long batch, now and then
                    write_index(out, jobs, rows)
                    written = time.perf_counter()
                if progress:
                    progress({**counts, "row": row})
    finally:
        write_index(out, jobs, rows)
    seconds = time.perf_counter() - t0
    ran = counts["done"] + counts["failed"] + counts["infeasible"]
    return {
        "jobs": len(jobs),
        "done": counts["done"],
        "infeasible": counts["infeasible"],
        "failed": counts["failed"],
        "skipped": counts["skipped"],
        "seconds": round(seconds, 2),
        "jobs_per_minute": round(60 * ran / seconds, 2) if seconds > 0 and ran else 0.0,
    }


__all__ = ["FINISHED", "claim_folder", "read_rows", "run_batch", "write_index"]

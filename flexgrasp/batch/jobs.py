"""Jobs of a batch: where they come from, how a worker runs one.

A job is a scene file (or a benchmark instance), a seed and overrides of the configuration.
Inputs (``flexgrasp batch INPUT...``):

- a folder: its ``*.yaml`` / ``*.yml`` scene files, in name order;
- a scene file, or a glob pattern of them (``'scenes/**/*.yaml'``);
- a JSONL file, one job per line: ``{"scene": "kitchen.yaml", "seed": 3, "options":
  {"search.iters": 300}, "id": "kitchen-3"}`` (scene paths relative to the JSONL file; only
  ``scene`` is required; ``options`` may also be a list of ``"section.key=value"``);
- ``--bench DIR --split S``: the instances of a benchmark split.

A job's id names its result folder (``results/<id>/``) and its index row: the scene file's
name without suffix (with ``-seedN`` when the job sets a seed) or the benchmark key, or the
JSONL line's ``id``. Two jobs with one id are refused: their results would overwrite each
other.
"""

from __future__ import annotations

import difflib
import glob
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from flexgrasp.benchmark.replicagrasp import ReplicaGraspSet
from flexgrasp.config import Config
from flexgrasp.errors import ConfigError, FlexgraspError
from flexgrasp.scene import load_scene
from flexgrasp.search import Models, grasp
from flexgrasp.search.run import with_scene_body

SCENE_SUFFIXES = (".yaml", ".yml")
JSONL_KEYS = ("scene", "seed", "options", "id", "bench", "key")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


class BatchError(FlexgraspError, ValueError):
    """A batch input (folder, glob, JSONL line, option) that names no usable job."""


@dataclass
class Job:
    """One search: a scene file, or instance ``key`` of the benchmark folder ``bench``; its
    seed (None: the configuration's) and ``section.key=value`` overrides."""

    id: str
    scene: str | None = None
    bench: str | None = None
    key: str | None = None
    seed: int | None = None
    options: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def config(self, base: Config) -> Config:
        """``base`` with this job's overrides and seed (a checked copy)."""
        extra = list(self.options)
        if self.seed is not None:
            extra.append(f"search.seed={self.seed}")
        if not extra:
            return base
        try:
            return base.with_overrides(extra)
        except ConfigError as exc:
            raise BatchError(f"job {self.id}: {exc}") from None


def _safe_id(text: str) -> str:
    return _UNSAFE.sub("_", text).strip("._") or "job"


def _scene_job(path: Path, seed: int | None = None, job_id: str | None = None, options=()):
    if not path.is_file():
        raise BatchError(f"scene file {path} does not exist")
    name = job_id or (path.stem if seed is None else f"{path.stem}-seed{seed}")
    return Job(_safe_id(str(name)), scene=str(path.resolve()), seed=seed, options=list(options))


def _options(value: Any, where: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, dict):
        return [
            f"{k}={json.dumps(v) if isinstance(v, list | dict) else v}" for k, v in value.items()
        ]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return list(value)
    raise BatchError(
        f'{where}: "options" must be an object {{"search.iters": 300}} or a list of '
        f'"section.key=value", not {type(value).__name__}'
    )


def _jsonl_jobs(path: Path) -> list[Job]:
    jobs = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"cannot read the job file {path}: {exc}") from None
    for n, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        where = f"{path}, line {n}"
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise BatchError(f"{where}: not JSON ({exc.msg}, column {exc.colno})") from None
        if not isinstance(row, dict):
            raise BatchError(f"{where}: a job is a JSON object, not {type(row).__name__}")
        for k in row:
            if k not in JSONL_KEYS:
                close = difflib.get_close_matches(k, JSONL_KEYS, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise BatchError(f"{where}: unknown key {k!r}{hint}; keys: {list(JSONL_KEYS)}")
        seed = row.get("seed")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise BatchError(f"{where}: seed must be an integer, not {seed!r}")
        options = _options(row.get("options"), where)
        if "scene" in row:
            scene = Path(str(row["scene"])).expanduser()
            scene = scene if scene.is_absolute() else path.parent / scene
            try:
                jobs.append(_scene_job(scene, seed, row.get("id"), options))
            except BatchError as exc:
                raise BatchError(f"{where}: {exc}") from None
        elif "bench" in row and "key" in row:
            bench = Path(str(row["bench"])).expanduser()
            bench = bench if bench.is_absolute() else path.parent / bench
            name = row.get("id") or (row["key"] if seed is None else f"{row['key']}-seed{seed}")
            jobs.append(
                Job(
                    _safe_id(str(name)),
                    bench=str(bench.resolve()),
                    key=str(row["key"]),
                    seed=seed,
                    options=options,
                )
            )
        else:
            raise BatchError(f'{where}: a job needs "scene" (or "bench" and "key")')
    return jobs


def collect_jobs(
    inputs: list[str | Path],
    bench: str | Path | None = None,
    split: str = "val",
    limit: int | None = None,
) -> list[Job]:
    """The jobs the inputs name (module docstring), in order; every input checked, every id
    unique. Raises :class:`BatchError` naming the input at fault."""
    jobs: list[Job] = []
    for given in inputs:
        path = Path(given).expanduser()
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix in SCENE_SUFFIXES)
            if not files:
                raise BatchError(f"the folder {path} holds no scene files (*.yaml, *.yml)")
            jobs += [_scene_job(p) for p in files]
        elif path.suffix == ".jsonl":
            if not path.is_file():
                raise BatchError(f"the job file {path} does not exist")
            jobs += _jsonl_jobs(path)
        elif path.is_file():
            if path.suffix not in SCENE_SUFFIXES:
                raise BatchError(
                    f"{path} is neither a scene file (.yaml, .yml), a job file (.jsonl) nor a "
                    "folder of scene files"
                )
            jobs.append(_scene_job(path))
        else:
            files = sorted(
                Path(p)
                for p in glob.glob(str(path), recursive=True)
                if Path(p).suffix in SCENE_SUFFIXES
            )
            if not files:
                raise BatchError(f"no scene files match {given!r} (a folder, file or glob)")
            jobs += [_scene_job(p) for p in files]
    if bench is not None:
        bench_path = Path(bench).expanduser()
        keys = ReplicaGraspSet(bench_path).keys(split)[: limit or None]
        if not keys:
            raise BatchError(f"the benchmark {bench_path} has no {split!r} instances")
        jobs += [Job(_safe_id(k), bench=str(bench_path.resolve()), key=k) for k in keys]
    elif limit:
        jobs = jobs[:limit]
    seen: dict[str, Job] = {}
    for job in jobs:
        if job.id in seen:
            first = seen[job.id].scene or seen[job.id].key
            raise BatchError(
                f"two jobs are named {job.id!r} ({first} and {job.scene or job.key}): their "
                'results would overwrite each other; name them with "id" in a JSONL file'
            )
        seen[job.id] = job
    if not jobs:
        raise BatchError("no jobs: give scene files, a folder, a JSONL file or --bench DIR")
    return jobs


class WorkerState:
    """What a worker keeps between jobs: the base configuration, the models and priors per
    body and model settings (loaded on first use), the benchmark sets it has opened."""

    def __init__(self, base: dict) -> None:
        self.base = Config.from_dict(base)
        self._models: dict[str, Models] = {}
        self._benches: dict[str, ReplicaGraspSet] = {}

    def models_for(self, cfg: Config) -> Models | None:
        if cfg.body.population:  # one body per drawn shape: grasp() loads them
            return None
        d = cfg.to_dict()
        key = json.dumps({k: d[k] for k in ("models", "priors", "body")}, sort_keys=True)
        if key not in self._models:
            self._models[key] = Models.load(cfg)
        return self._models[key]

    def bench(self, folder: str) -> ReplicaGraspSet:
        if folder not in self._benches:
            self._benches[folder] = ReplicaGraspSet(folder)
        return self._benches[folder]


def run_job(state: WorkerState, payload: dict) -> dict:
    """A worker's part of one job: the search, and the result folder written under
    ``payload["out"]/results/<id>/``. Returns the index row's findings."""
    job = Job(**payload["job"])
    cfg = job.config(state.base)
    scene = load_scene(job.scene) if job.scene else state.bench(job.bench).scene(job.key)
    models = state.models_for(with_scene_body(cfg, scene))
    result = grasp(scene, cfg, models=models)
    if result.interrupted:  # a cut search must not be recorded as finished
        raise KeyboardInterrupt
    folder = Path(payload["out"]) / "results" / job.id
    result.save(folder)
    return {
        "feasible": result.feasible,
        "reason": result.reason,
        "samples": len(result),
        "metrics": result.metrics,
        "timings": result.info.get("timings", {}),
    }


__all__ = ["BatchError", "Job", "WorkerState", "collect_jobs", "run_job"]

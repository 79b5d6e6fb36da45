"""The same jobs in this process or on Ray actors (``flexgrasp batch``, ``flexgrasp eval
bench --workers``).

A job is a name and a picklable payload, run by a module-level function ``run(state,
payload) -> dict``; ``state`` is what ``setup()`` built once per worker (the models and
priors: loading them costs seconds, a job at small settings a few more). The pool knows
nothing of grasping.

Why Ray actors and not tasks: an actor keeps its models between jobs. Each actor runs one
job at a time and gets the next when it returns, so a slow job never holds others back.

Faults, each handled where it is cheapest:

- a job that raises returns a ``failed`` outcome with the error (caught inside the worker:
  the actor lives on, the batch goes on);
- a worker killed mid-job (``kill -9``, a lost node) is restarted by Ray, which runs its job
  again (``max_restarts`` / ``max_task_retries``); the caller sees one outcome per job, since
  only the driver records outcomes;
- Ctrl-C in the driver stops the actors and the local Ray it started; the outcomes recorded
  so far stay.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from flexgrasp.errors import FlexgraspError

#: a Ray address that means "this machine": join a cluster started here, else start one
RAY_AUTO = "auto"
#: start a Ray of our own inside this process (stopped when the pool closes)
RAY_LOCAL = "local"


class PoolError(FlexgraspError, RuntimeError):
    """Ray is missing, cannot be reached, or every worker died."""


@dataclass
class Outcome:
    """What one job came to: ``status`` ``done`` (``value`` is the job's dict) or ``failed``
    (``error`` says why); where and how long it ran (seconds of the last attempt)."""

    job: str
    status: str
    value: dict | None = None
    error: str | None = None
    host: str = ""
    pid: int = 0
    seconds: float = 0.0


def run_one(run: Callable[[Any, Any], dict], state: Any, job: str, payload: Any) -> Outcome:
    """``run(state, payload)`` as an :class:`Outcome`: an exception is a failed outcome with
    its message and the last lines of its traceback (KeyboardInterrupt passes through)."""
    t = time.perf_counter()
    try:
        value, status, error = run(state, payload), "done", None
    except Exception as exc:  # noqa: BLE001 - any error of a job is that job's failure
        tail = "".join(traceback.format_exc().splitlines(True)[-6:])
        value, status, error = None, "failed", f"{type(exc).__name__}: {exc}\n{tail}"
    return Outcome(
        job,
        status,
        value,
        error,
        socket.gethostname(),
        os.getpid(),
        round(time.perf_counter() - t, 3),
    )


class Worker:
    """One worker: its state built by ``setup`` on the first job (a failing setup fails that
    job, and the next job tries again), ``threads`` torch threads (None: torch's default)."""

    def __init__(self, setup: Callable[[], Any] | None, threads: int | None = None) -> None:
        if threads:
            import torch

            torch.set_num_threads(threads)
            # libigl's winding numbers and distances start one thread per core unless told
            # (read at its first parallel call, which comes later): two workers of one CPU
            # would each run two
            os.environ["IGL_NUM_THREADS"] = str(threads)
        self.setup = setup
        self.state: Any = None
        self.ready = setup is None

    def run(self, run: Callable[[Any, Any], dict], job: str, payload: Any) -> Outcome:
        if not self.ready:
            t = time.perf_counter()
            built = run_one(lambda setup, _: {"state": setup()}, self.setup, job, None)
            if built.status != "done":
                return built
            self.state, self.ready = built.value["state"], True
            out = run_one(run, self.state, job, payload)
            out.seconds = round(time.perf_counter() - t, 3)  # the first job pays the setup
            return out
        return run_one(run, self.state, job, payload)

    def pid(self) -> int:
        return os.getpid()


@dataclass
class WorkerPool:
    """``workers`` workers running jobs; ``ray`` None: in this process (one worker only),
    else :data:`RAY_LOCAL`, :data:`RAY_AUTO` or a cluster address (``host:6379``,
    ``ray://host:10001``). ``cpus`` / ``gpus`` are each actor's Ray resources; ``threads``
    its torch threads (default: its CPUs, so that workers do not oversubscribe the cores).
    ``retries``: restarts of a killed worker and runs of its job again."""

    setup: Callable[[], Any] | None
    workers: int = 1
    ray: str | None = None
    cpus: float = 1.0
    gpus: float = 0.0
    threads: int | None = None
    retries: int = 3
    #: jobs running now (for progress bars)
    running: int = 0
    _actors: list = field(default_factory=list)
    _started_ray: bool = False
    _local: Worker | None = None

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise PoolError(f"--workers must be at least 1, not {self.workers}")
        if self.ray is None and self.workers > 1:
            raise PoolError(
                f"{self.workers} workers need Ray: add --ray local (this machine) or --ray "
                "ADDRESS (a cluster); --workers 1 runs in this process"
            )

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> WorkerPool:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        if self.ray is None:
            self._local = Worker(self.setup, self.threads)
            return
        ray = _import_ray()
        if not ray.is_initialized():
            self._started_ray = True
            self._init_ray(ray)
        threads = self.threads or max(int(self.cpus), 1)
        remote = ray.remote(Worker).options(
            num_cpus=self.cpus,
            num_gpus=self.gpus,
            max_restarts=self.retries,
            max_task_retries=self.retries,
        )
        self._actors = [remote.remote(self.setup, threads) for _ in range(self.workers)]

    def _init_ray(self, ray) -> None:
        quiet = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        # address="local": a Ray of our own, even where a cluster started here (or the file
        # a stopped one left in /tmp/ray) would otherwise be joined
        own = {"address": "local", "num_cpus": max(self.workers * self.cpus, 1), **quiet}
        if self.ray == RAY_LOCAL:
            ray.init(**own)
            return
        try:
            # Ray Client (ray://) takes none of the local options
            ray.init(address=self.ray, **({} if self.ray.startswith("ray://") else quiet))
        except ConnectionError as exc:
            if self.ray != RAY_AUTO:
                self._started_ray = False
                raise PoolError(
                    f"cannot reach the Ray cluster at {self.ray!r} ({exc}); start it there "
                    "with `ray start --head` and pass its address, or use --ray local"
                ) from None
            ray.init(**own)

    def close(self) -> None:
        """Stop the actors, and the Ray this pool started."""
        if self.ray is None:
            return
        ray = _import_ray()
        for actor in self._actors:
            try:
                ray.kill(actor)
            except Exception:  # noqa: BLE001,S110 - already gone
                pass
        self._actors = []
        if self._started_ray and ray.is_initialized():
            _stop_autoscaler_monitor(ray)
            ray.shutdown()
        self._started_ray = False

    def worker_pids(self) -> list[int]:
        """The process ids of the workers (the tests kill one)."""
        if self.ray is None:
            return [os.getpid()]
        ray = _import_ray()
        return ray.get([a.pid.remote() for a in self._actors])

    # ------------------------------------------------------------------ running
    def map(
        self, run: Callable[[Any, Any], dict], jobs: Iterable[tuple[str, Any]]
    ) -> Iterator[Outcome]:
        """One :class:`Outcome` per job, in the order they finish."""
        if self.ray is None:
            for job, payload in jobs:
                self.running = 1
                yield self._local.run(run, job, payload)
            self.running = 0
            return
        yield from self._map_ray(run, list(jobs))

    def _map_ray(self, run, jobs: list[tuple[str, Any]]) -> Iterator[Outcome]:
        ray = _import_ray()
        from ray.exceptions import RayError

        todo = list(reversed(jobs))
        flying: dict = {}  # object ref -> (actor, job name)

        def submit(actor) -> None:
            if todo:
                job, payload = todo.pop()
                flying[actor.run.remote(run, job, payload)] = (actor, job)

        for actor in self._actors:
            submit(actor)
        while flying:
            self.running = len(flying)
            ready, _ = ray.wait(list(flying), num_returns=1, timeout=1.0)
            for ref in ready:
                actor, job = flying.pop(ref)
                try:
                    out = ray.get(ref)
                except RayError as exc:  # the worker died more often than it may restart
                    out = Outcome(job, "failed", error=f"worker lost: {exc}".splitlines()[0])
                    self._actors = [a for a in self._actors if a is not actor]
                    if not self._actors and (todo or flying):
                        raise PoolError(
                            f"every worker died (the last on job {job}: {out.error}); "
                            "rerun the same command to go on"
                        ) from None
                    yield out
                    continue
                submit(actor)
                yield out
        self.running = 0


def _stop_autoscaler_monitor(ray) -> None:
    """Stop the autoscaler monitor of the Ray this process started, before ``ray.shutdown``.

    ``ray.shutdown`` stops the GCS server before the monitor; the monitor's SIGTERM handler
    then reports to the stopped GCS and is killed after a one-second grace period, a second
    of every local batch (1.45 -> 0.43 s, Ray 2.60). Stopped while the GCS still runs, it
    exits at once. A local Ray has no autoscaler to lose; a Ray without the private node
    handle (another version) just shuts down the slow way."""
    node = getattr(getattr(ray, "_private", None), "worker", None)
    node = getattr(node, "_global_node", None)
    if node is None or not node.is_head():
        return
    try:
        node.kill_monitor(check_alive=False)
    except Exception:  # noqa: BLE001,S110 - ray.shutdown stops it anyway
        pass


def _import_ray():
    try:
        import ray
    except ImportError:
        raise PoolError(
            "Ray is not installed: pip install 'ray==2.60.0' (or flexgrasp[ray]); "
            "--workers 1 without --ray runs in this process"
        ) from None
    return ray


__all__ = ["RAY_AUTO", "RAY_LOCAL", "Outcome", "PoolError", "Worker", "WorkerPool", "run_one"]

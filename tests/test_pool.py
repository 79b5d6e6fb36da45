"""The worker pool in this process (Ray's side is in test_batch.py and test_benchmark.py):
a raising job is a failed outcome, a failing setup is retried on the next job, Ctrl-C
passes through, and more than one worker asks for Ray."""

import os
import subprocess
import sys

import pytest

from flexgrasp.pool import PoolError, Worker, WorkerPool

CALLS = {"setup": 0}


def _flaky_setup():
    CALLS["setup"] += 1
    if CALLS["setup"] == 1:
        raise OSError("models not there yet")
    return {"scale": 10}


def _job(state, x):
    if x == "boom":
        raise ValueError("a bad scene")
    if x == "stop":
        raise KeyboardInterrupt
    return {"y": state["scale"] * x}


def test_failures_are_outcomes_and_setup_is_retried():
    CALLS["setup"] = 0
    with WorkerPool(_flaky_setup) as pool:
        out = list(pool.map(_job, [("a", 1), ("b", 2), ("c", "boom"), ("d", 4)]))
    assert [o.job for o in out] == ["a", "b", "c", "d"]
    assert out[0].status == "failed" and "OSError: models not there yet" in out[0].error
    assert out[1].status == "done" and out[1].value == {"y": 20}  # the setup ran again
    assert out[2].status == "failed" and "ValueError: a bad scene" in out[2].error
    assert out[3].value == {"y": 40} and CALLS["setup"] == 2  # and then once only
    assert all(o.pid and o.host for o in out)


def test_ctrl_c_in_a_job_stops_the_pool():
    worker = Worker(None)
    with pytest.raises(KeyboardInterrupt):
        worker.run(_job, "x", "stop")


def test_more_than_one_worker_needs_ray():
    with pytest.raises(PoolError, match="--ray local"):
        WorkerPool(None, workers=2)
    with pytest.raises(PoolError, match="at least 1"):
        WorkerPool(None, workers=0)


def test_a_worker_of_one_thread_keeps_torch_and_libigl_to_one():
    # in a child process: the settings are process-wide
    code = (
        "import os, torch\n"
        "from flexgrasp.pool import Worker\n"
        "Worker(None, threads=1)\n"
        "print(torch.get_num_threads(), os.environ.get('IGL_NUM_THREADS'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "IGL_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.split() == ["1", "1"]

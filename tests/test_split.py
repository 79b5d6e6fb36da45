"""Search steps shared out over forked helper processes (search/split.py): the same result
bit for bit whatever the count, helpers only while batches are large enough, a lost helper's
rows stepped by the parent, a failing helper's error raised with its traceback."""

import contextlib
import multiprocessing
import os
import signal
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from flexgrasp.config import Config
from flexgrasp.search import grasp
from flexgrasp.search.problem import GraspProblem
from flexgrasp.search.split import StepSplit, can_fork

pytestmark = pytest.mark.skipif(not can_fork(), reason="helpers are forked (Linux)")

# 96 candidates in parts of 64 and 32 (two processes) or of 32 (three), then 48 in parts of 32
# and 16, then 24 in one; RefineNet in the last three iterations
SPLIT = [
    "search.latents=96",
    "search.iters=12",
    "search.prune_iters=[4,8]",
    "search.keep=4",
    "search.grasp_refine_from_iter=9",
    "search.lr_drop_iter=9",
    "search.split_min_candidates=16",
    "geometry.sdf_voxel_m=0.02",
]


def config(processes: int) -> Config:
    return Config().with_overrides(SPLIT + [f"search.step_processes={processes}"])


@contextlib.contextmanager
def torch_threads(n: int):
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def helpers() -> list[multiprocessing.Process]:
    return [p for p in multiprocessing.active_children() if p.name == "flexgrasp-step"]


@pytest.fixture(scope="module")
def alone(models, demo_scene):
    with torch_threads(2):
        return grasp(demo_scene, config(1), models=models)


def same(a, b) -> bool:
    return all(np.array_equal(a.arrays[k], b.arrays[k]) for k in a.arrays) and all(
        np.array_equal(a.losses[k], b.losses[k]) for k in a.losses
    )


@pytest.mark.parametrize("processes", [2, 3])
def test_a_split_search_gives_the_one_process_result(models, demo_scene, alone, processes):
    seen = []

    def count(row):
        seen.append((row["survivors"], len(helpers()), torch.get_num_threads()))

    with torch_threads(processes):
        result = grasp(demo_scene, config(processes), models=models, progress=count)
        assert torch.get_num_threads() == processes  # given back
    assert same(result, alone)
    # helpers while a batch makes two parts of 16 or more; the threads shared out meanwhile
    by_size = {survivors: (n, threads) for survivors, n, threads in seen}
    assert by_size[96] == by_size[48] == (processes - 1, 1)  # one thread each
    assert by_size[24] == (0, processes)
    assert helpers() == []


def test_a_lost_helper_is_replaced_by_this_process(models, demo_scene, alone):
    def kill(row):
        if row["iter"] == 1:
            (helper,) = helpers()
            os.kill(helper.pid, signal.SIGKILL)

    with torch_threads(2), pytest.warns(RuntimeWarning, match="helper process .* stopped"):
        result = grasp(demo_scene, config(2), models=models, progress=kill)
    assert same(result, alone)
    assert helpers() == []


def test_a_failing_helper_raises_its_error(models, demo_scene, monkeypatch):
    parent, evaluate = os.getpid(), GraspProblem.evaluate

    def fails_in_helpers(self, *args, **kwargs):
        if os.getpid() != parent:
            raise ValueError("a bad step in a helper")
        return evaluate(self, *args, **kwargs)

    monkeypatch.setattr(GraspProblem, "evaluate", fails_in_helpers)
    with torch_threads(2), pytest.raises(RuntimeError, match="(?s)helper.*a bad step"):
        grasp(demo_scene, config(2), models=models)
    assert helpers() == []


def test_one_thread_or_one_process_never_forks(models, demo_scene):
    problem = [SimpleNamespace(device=torch.device("cpu"))]  # the split asks their device
    with torch_threads(1):
        assert StepSplit(problem, 4, 1).processes == 1  # a worker given one thread
    with torch_threads(2):
        assert StepSplit(problem, 1, 1).processes == 1
        split = StepSplit(problem, 2, 16)
        assert [split.bounds(n) for n in (31, 32, 48, 64, 125, 500)] == [
            [0, 31],
            [0, 32],  # no part begins at 16
            [0, 32, 48],
            [0, 32, 64],
            [0, 64, 125],
            [0, 256, 500],
        ]
    with torch_threads(4):
        # a thread per process: four threads and at most two processes step alone
        assert StepSplit(problem, 2, 16).processes == 1
        assert StepSplit(problem, 4, 32).bounds(250) == [0, 64, 128, 192, 250]


def test_an_interrupted_split_search_keeps_its_candidates_and_stops_its_helpers(models, demo_scene):
    def stop(row):
        if row["iter"] == 2:
            assert len(helpers()) == 1
            raise KeyboardInterrupt

    with torch_threads(2):
        result = grasp(demo_scene, config(2), models=models, progress=stop)
        assert torch.get_num_threads() == 2
    assert result.interrupted and len(result) == 4 and result.info["iterations"] == 3
    assert helpers() == []

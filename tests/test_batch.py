"""Batches of scenes (``flexgrasp batch``): jobs from folders, globs and JSONL files; one
result and one index row per job, in this process and on a local Ray that the tests start
and stop; a failing scene is one failed row; a rerun skips finished jobs; a worker killed
with kill -9 mid-batch leaves every job recorded exactly once."""

import json
import os
import shutil
import signal

import pytest
from typer.testing import CliRunner

from flexgrasp.batch import BatchError, collect_jobs, run_batch
from flexgrasp.cli import app
from flexgrasp.config import Config
from flexgrasp.scene import DEMO_SCENE

SMALL = [
    "search.latents=16",
    "search.iters=12",
    "search.prune_iters=[4,8]",
    "search.keep=2",
    "search.grasp_refine_from_iter=10",
    "search.lr_drop_iter=10",
    "geometry.sdf_voxel_m=0.03",
    "search.reach_steps=5",
    "search.contact_steps=5",
    "search.max_hand_residual_mm=1000",  # a few iterations do not join the hands: still done
]


def _scenes(folder, names, broken=()):
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy(DEMO_SCENE, folder / f"{name}.yaml")
    for name in broken:  # loads as YAML; its mesh file is missing: fails in the worker
        text = DEMO_SCENE.read_text().replace("grab: mug", "mesh: no_such_mug.ply")
        (folder / f"{name}.yaml").write_text(text)
    return folder


def _rows(out):
    return [json.loads(line) for line in (out / "index.jsonl").read_text().splitlines()]


def test_jobs_from_folders_globs_and_jsonl(tmp_path):
    scenes = _scenes(tmp_path / "scenes", ["a", "b"])
    assert [j.id for j in collect_jobs([scenes])] == ["a", "b"]
    assert [j.id for j in collect_jobs([str(scenes / "*.yaml")])] == ["a", "b"]
    lines = [
        {"scene": "scenes/a.yaml", "seed": 3, "options": {"search.iters": 30}},
        {"scene": "scenes/a.yaml", "seed": 4, "options": ["search.keep=2"]},
        {"scene": "scenes/b.yaml", "id": "b custom"},
    ]
    jobs_file = tmp_path / "jobs.jsonl"
    jobs_file.write_text("".join(json.dumps(x) + "\n" for x in lines))
    jobs = collect_jobs([jobs_file])
    assert [j.id for j in jobs] == ["a-seed3", "a-seed4", "b_custom"]
    cfg = jobs[0].config(Config())
    assert cfg.search.iters == 30 and cfg.search.seed == 3
    assert jobs[1].config(Config()).search.keep == 2


@pytest.mark.parametrize(
    "line, message",
    [
        ('{"scene": "scenes/a.yaml", "sed": 3}', "did you mean 'seed'"),
        ('{"scene": "scenes/a.yaml"', "line 1: not JSON"),
        ('{"scene": "scenes/none.yaml"}', "does not exist"),
        ('{"scene": "scenes/a.yaml", "seed": "x"}', "seed must be an integer"),
        ('{"seed": 1}', 'needs "scene"'),
    ],
)
def test_bad_job_lines_are_named(tmp_path, line, message):
    _scenes(tmp_path / "scenes", ["a"])
    jobs_file = tmp_path / "jobs.jsonl"
    jobs_file.write_text(line + "\n")
    with pytest.raises(BatchError, match=message):
        collect_jobs([jobs_file])


def test_duplicate_ids_and_empty_inputs_are_refused(tmp_path):
    one = _scenes(tmp_path / "one", ["a"])
    two = _scenes(tmp_path / "two", ["a"])
    with pytest.raises(BatchError, match="two jobs are named 'a'"):
        collect_jobs([one, two])
    with pytest.raises(BatchError, match="no scene files match"):
        collect_jobs([str(tmp_path / "nothing*.yaml")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(BatchError, match="holds no scene files"):
        collect_jobs([tmp_path / "empty"])


def test_a_bad_option_stops_the_batch_before_any_job(tmp_path):
    jobs_file = tmp_path / "jobs.jsonl"
    _scenes(tmp_path / "scenes", ["a"])
    jobs_file.write_text(json.dumps({"scene": "scenes/a.yaml", "options": {"search.itres": 3}}))
    jobs = collect_jobs([jobs_file])
    with pytest.raises(BatchError, match="job a: .*iters"):
        run_batch(jobs, tmp_path / "out", Config())
    assert not (tmp_path / "out" / "results").exists()


def test_in_process_batch_records_failures_and_a_rerun_skips_done_jobs(tmp_path):
    scenes = _scenes(tmp_path / "scenes", ["a", "b"], broken=["c"])
    out = tmp_path / "out"
    cfg = Config().with_overrides(SMALL)
    summary = run_batch(collect_jobs([scenes]), out, cfg)
    assert (summary["jobs"], summary["done"], summary["failed"]) == (3, 2, 1)
    rows = {r["job"]: r for r in _rows(out)}
    assert rows["c"]["status"] == "failed" and "no_such_mug.ply" in rows["c"]["error"]
    for name in "ab":
        assert rows[name]["status"] == "done" and rows[name]["samples"] == 2
        assert (out / rows[name]["result"] / "result.json").is_file()
    # the rerun runs the failed job again (it fails again) and nothing else
    stamp = (out / "index" / "a.json").stat().st_mtime_ns
    again = run_batch(collect_jobs([scenes]), out, cfg)
    assert (again["skipped"], again["failed"], again["done"]) == (2, 1, 0)
    assert (out / "index" / "a.json").stat().st_mtime_ns == stamp
    assert len(_rows(out)) == 3
    # another base configuration in the same folder is refused
    with pytest.raises(BatchError, match="another configuration"):
        run_batch(collect_jobs([scenes]), out, cfg.with_overrides(["search.keep=3"]))


def test_cli_batch_exit_status_and_summary(tmp_path):
    scenes = _scenes(tmp_path / "scenes", [], broken=["c"])
    args = ["batch", str(scenes), "--out", str(tmp_path / "out")]
    for kv in SMALL:
        args += ["--set", kv]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 1, res.output  # a job failed
    assert json.loads(res.output.strip().splitlines()[-1])["failed"] == 1
    res = CliRunner().invoke(app, ["batch", "--out", str(tmp_path / "o2")])
    assert res.exit_code != 0 and isinstance(res.exception, BatchError)


def test_ray_batch_survives_a_killed_worker(tmp_path):
    pytest.importorskip("ray")
    import ray

    scenes = _scenes(tmp_path / "scenes", ["s1", "s2", "s3", "s4"])
    out = tmp_path / "out"
    cfg = Config().with_overrides(SMALL)
    killed = []

    def progress(counts):
        row = counts["row"]
        # the worker of the first finished job has already started its next one: kill it
        if row is not None and not killed:
            os.kill(row["pid"], signal.SIGKILL)
            killed.append(row["pid"])

    assert not ray.is_initialized()
    summary = run_batch(collect_jobs([scenes]), out, cfg, workers=2, ray="local", progress=progress)
    assert not ray.is_initialized()  # the Ray this batch started is stopped
    assert killed and summary["done"] == 4 and summary["failed"] == 0
    rows = _rows(out)
    assert sorted(r["job"] for r in rows) == ["s1", "s2", "s3", "s4"]  # none lost, none twice
    assert all((out / r["result"] / "result.npz").is_file() for r in rows)
    assert len({r["pid"] for r in rows}) >= 2
    assert len(list((out / "results").iterdir())) == 4


def test_ctrl_c_keeps_the_finished_rows_and_a_rerun_runs_the_rest(tmp_path):
    scenes = _scenes(tmp_path / "scenes", ["a", "b"])
    out = tmp_path / "out"
    cfg = Config().with_overrides(SMALL)

    def interrupt(counts):
        if counts["row"] is not None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_batch(collect_jobs([scenes]), out, cfg, progress=interrupt)
    assert [r["job"] for r in _rows(out)] == ["a"]
    again = run_batch(collect_jobs([scenes]), out, cfg)
    assert (again["skipped"], again["done"]) == (1, 1)
    assert [r["job"] for r in _rows(out)] == ["a", "b"]


def test_jobs_from_a_benchmark_split(tmp_path):
    from flexgrasp.benchmark.build import build_benchmark

    bench = tmp_path / "bench"
    build_benchmark(bench, seed=0, workers=1, objects=["mug"], receptacles=["table"])
    jobs = collect_jobs([], bench=bench, split="val", limit=1)
    assert len(jobs) == 1 and jobs[0].key and jobs[0].id == jobs[0].key
    summary = run_batch(jobs, tmp_path / "out", Config().with_overrides(SMALL))
    assert summary["done"] == 1
    row = _rows(tmp_path / "out")[0]
    assert row["bench"] == str(bench.resolve()) and row["samples"] == 2


def test_ray_address_joins_a_running_cluster(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    ray_cli = Path(sys.executable).with_name("ray")
    with socket.socket() as s:  # a free port for the head node
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # --block keeps the cluster's processes in this one process group: the test stops them
    # alone (`ray stop` would stop every Ray on the machine, a user's batch included)
    # a throwaway cluster on localhost: no token (Ray's token would be shared through
    # ~/.ray with any other cluster of this user)
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    head = subprocess.Popen(
        [
            str(ray_cli),
            "start",
            "--head",
            f"--port={port}",
            "--num-cpus=2",
            "--block",
            "--include-dashboard=false",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        for _ in range(120):  # the head listens within seconds
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        scenes = _scenes(tmp_path / "scenes", ["a", "b"])
        # the same command as on one machine, in a process of its own (as a user runs it)
        args = [str(Path(sys.executable).with_name("flexgrasp")), "batch", str(scenes)]
        args += ["--out", str(tmp_path / "out"), "--workers", "2", "--ray", f"127.0.0.1:{port}"]
        for kv in SMALL:
            args += ["--set", kv]
        done = subprocess.run(args, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        assert json.loads(done.stdout.strip().splitlines()[-1])["done"] == 2
        assert [r["job"] for r in _rows(tmp_path / "out")] == ["a", "b"]
        assert {r["host"] for r in _rows(tmp_path / "out")}
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)

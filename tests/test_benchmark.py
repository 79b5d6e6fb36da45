"""The benchmark: receptacles, physics placement, the ReplicaGrasp format, the paper's
metrics on analytic cases, and the resumable evaluation."""

import json

import numpy as np
import pytest
import trimesh

from flexgrasp.benchmark.build import build_benchmark
from flexgrasp.benchmark.receptacles import all_receptacles
from flexgrasp.benchmark.replicagrasp import (
    BenchmarkError,
    Instance,
    ReplicaGraspSet,
    parse_key,
    write_dset_info,
    write_receptacles,
)
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.metrics import (
    ground_distance_cm,
    object_contact_penetration,
    obstacle_penetration,
    pairwise_diversity_cm,
    sigma_to_metres,
)
from flexgrasp.posture import POSTURE_METRIC_KEYS

SMALL_BUILD = {
    "objects": ["cubesmall", "mug"],
    "receptacles": ["table", "counter_drawer_top_left", "fridge_middle"],
}


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    manifest = build_benchmark(out, seed=0, workers=1, **SMALL_BUILD)
    return out, manifest


def test_receptacles_cover_replicacad_kinds_and_are_watertight():
    recs = all_receptacles()
    names = {r.name for r in recs}
    assert len(recs) >= 24
    for required in (
        "fridge_top",
        "fridge_middle",
        "fridge_bottom",
        "kitchen_sink",
        "table",
        "tv_stand",
        "sofa",
        "chair",
        "wall_cabinet",
    ):
        assert required in names
    for row in ("top", "middle", "bottom"):
        for side in ("left", "right"):
            assert f"counter_drawer_{row}_{side}" in names and f"cupboard_{row}_{side}" in names
    for r in recs:
        assert len(r.states) == len(r.supports) == len(r.state_labels)
        for s, sup in enumerate(r.supports):
            m = r.mesh(s)
            assert m.is_watertight, r.name
            # the support lies within the furniture's footprint, at a household height
            lo, hi = m.bounds
            assert lo[0] <= sup.center[0] <= hi[0] and lo[1] <= sup.center[1] <= hi[1]
            assert 0.05 <= sup.height <= 2.0
    assert len(next(r for r in recs if r.name == "fridge_top").states) == 3  # door angles
    assert len(next(r for r in recs if r.name == "counter_drawer_top_left").states) == 3


def test_placed_objects_rest_on_their_support(small_set):
    out, manifest = small_set
    assert manifest["kept"] >= 0.8 * manifest["attempted"]
    bench = ReplicaGraspSet(out)
    recs = {r.name: r for r in all_receptacles()}
    for key in bench.keys():
        inst = bench.instances[key]
        scene = bench.scene(key)
        sup = recs[inst.receptacle].supports[inst.state]
        assert abs(scene.object_mesh.vertices[:, 2].min() - sup.height) < 0.015, key
        # at rest on the surface, not inside the furniture
        sd = ExactSDF(scene.obstacles, margin_m=0.0).query(scene.object_mesh.vertices)[0]
        assert (sd < -0.005).mean() < 0.02, key
        R = inst.rotation
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        if inst.orientation == "up":  # upright: only turned about z (it may settle a little)
            assert R[2, 2] > 0.95, key


def test_build_is_deterministic_for_a_seed(small_set, tmp_path):
    out, manifest = small_set
    again = build_benchmark(tmp_path / "a", seed=0, workers=2, **SMALL_BUILD)
    strip = lambda m: [{k: v for k, v in r.items() if k != "attempts"} for r in m["instances"]]  # noqa: E731
    assert strip(again) == strip(manifest)
    other = build_benchmark(tmp_path / "b", seed=1, workers=1, **SMALL_BUILD)
    assert strip(other) != strip(manifest)


def test_reader_on_real_format_files_without_manifest(tmp_path):
    key = "mug_receptacle_aabb_Tbl2_Top1_frl_apartment_table_02_up_3"
    assert parse_key(key) == ("mug", "receptacle_aabb_Tbl2_Top1_frl_apartment_table_02", "up", 3)
    with pytest.raises(BenchmarkError):
        parse_key("mug_up")
    R = trimesh.transformations.rotation_matrix(0.5, [0, 0, 1])[:3, :3]
    insts = [
        Instance(
            key,
            "mug",
            "receptacle_aabb_Tbl2_Top1_frl_apartment_table_02",
            "up",
            3,
            np.array([0.1, 0.2, 0.8]),
            R,
            1,
        )
    ]
    write_dset_info(tmp_path / "dset_info.npz", insts)
    box = trimesh.creation.box(extents=[1, 1, 0.05])
    write_receptacles(
        tmp_path / "receptacles.npz",
        {"receptacle_aabb_Tbl2_Top1_frl_apartment_table_02": [box, box]},
    )
    bench = ReplicaGraspSet(tmp_path)
    assert bench.keys() == [key] and bench.keys("val") == [key]  # < 500: all in val
    scene = bench.scene(key)
    from flexgrasp.data.objects import load_object_raw

    raw = np.asarray(load_object_raw("mug").vertices)
    assert np.allclose(scene.object_mesh.vertices, raw @ R.T + [0.1, 0.2, 0.8])
    assert len(scene.obstacles) == 1
    with pytest.raises(BenchmarkError, match="dset_info.npz"):
        ReplicaGraspSet(tmp_path / "nothing")


# ------------------------------------------------------------------ metrics
def test_contact_and_penetration_of_a_sphere_half_inside_a_box():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.2])  # top face at z = 0.1
    v = np.asarray(sphere.vertices) + [0, 0, 0.1]  # centred on the top face
    for sigma_mm in (1.0, 5.0):
        contact, penet = object_contact_penetration(
            v, box.vertices, box.faces, (sigma_mm / 1000) ** 2
        )
        dz = v[:, 2] - 0.1  # the signed distance to the box near its top face
        tol = sigma_mm / 1000
        assert contact == pytest.approx(100 * np.mean(np.abs(dz) <= tol), abs=1e-9)
        assert penet == pytest.approx(100 * np.mean(dz < -tol), abs=1e-9)
        assert 40 < penet < 50  # half the sphere, less the contact band


def test_obstacle_penetration_ground_and_diversity():
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    exact = ExactSDF([box], margin_m=0.005)  # the metric removes the search's margin
    pts = np.stack(np.meshgrid(np.linspace(-0.9, 0.1, 20), [0.0], [0.0]), -1).reshape(-1, 3)
    inside = np.mean(pts[:, 0] > -0.5 + 0.001) * 100
    assert obstacle_penetration(pts, exact, 1e-6) == pytest.approx(inside)
    assert obstacle_penetration(pts, None) == 0.0
    assert ground_distance_cm(np.array([[0, 0, 0.03], [0, 0, 1.0]])) == pytest.approx(3.0)
    a = np.random.default_rng(0).normal(size=(50, 3))
    assert pairwise_diversity_cm(np.stack([a, a])) == 0.0
    assert pairwise_diversity_cm(np.stack([a, a + [0.03, 0, 0]])) == pytest.approx(3.0)
    assert sigma_to_metres(1e-6) == pytest.approx(0.001)


def test_obstacle_penetration_queries_only_the_bounding_box_and_counts_as_all():
    """Only vertices in the obstacles' bounding box are queried, yet the figure is the one
    every vertex's exact distance gives, on an open mesh too (a box without its top)."""
    box = trimesh.creation.box(extents=[0.6, 0.4, 0.8])
    box.apply_translation([0.0, 0.0, 0.4])
    top = np.flatnonzero(box.triangles_center[:, 2] > 0.79)
    open_box = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    rng = np.random.default_rng(1)
    pts = rng.uniform([-1.0, -1.0, -0.2], [1.0, 1.0, 1.4], (20_000, 3))
    for mesh in (box, open_box):
        exact = ExactSDF([mesh], margin_m=0.005)
        queried = []
        original = exact.query
        exact.query = lambda p, o=original, q=queried: q.append(len(p)) or o(p)
        every = 100 * np.mean(original(pts)[0] + exact.margin_m < -0.001)
        assert obstacle_penetration(pts, exact, 1e-6) == every
        assert 0 < every < 20 and sum(queried) < 0.25 * len(pts)


# ------------------------------------------------------------------ evaluation
def test_eval_is_resumable_and_writes_the_reports(small_set, tmp_path):
    from flexgrasp.config import Config
    from flexgrasp.evaluate.benchmark import run_benchmark_eval

    out, _ = small_set
    cfg = Config().with_overrides(
        [
            "search.latents=12",
            "search.iters=6",
            "search.keep=3",
            "search.prune_iters=[3]",
            "geometry.sdf_voxel_m=0.02",
        ]
    )
    run = tmp_path / "runs" / "flex"
    metrics = run_benchmark_eval(out, run, cfg, split="val", limit=2)
    for key in (
        "obj_contact_pct",
        "obj_penet_pct",
        "obst_penet_pct",
        "ground_cm",
        "div_samp_cm",
        "div_all_cm",
        "hand_match_mm",
        "seconds_per_instance",
        "instances",
        *POSTURE_METRIC_KEYS,
    ):
        assert key in metrics
    assert metrics["instances"] + metrics["infeasible"] >= 2
    for name in (
        "rows.jsonl",
        "metrics.json",
        "table.md",
        "table.csv",
        "by_height.png",
        "sigma.png",
        "posture.png",
        "contact_sheet.png",
        "random_sheet.png",
    ):
        assert (run / name).is_file(), name
    rows = [json.loads(x) for x in (run / "rows.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and set(rows[0]["by_sigma_mm"]) == {"0.5", "1.0", "2.0", "5.0"}
    stamp = {p.name: p.stat().st_mtime_ns for p in (run / "rows").glob("*.json")}
    again = run_benchmark_eval(out, run, cfg, split="val", limit=2)  # resumes: nothing to do
    assert {p.name: p.stat().st_mtime_ns for p in (run / "rows").glob("*.json")} == stamp
    assert again["obj_contact_pct"] == pytest.approx(metrics["obj_contact_pct"])
    table = (run / "table.md").read_text()
    # a rerun into the same folder with another configuration is refused, naming the change
    from flexgrasp.benchmark.replicagrasp import BenchmarkError

    other = cfg.with_overrides(["search.seed=1"])
    with pytest.raises(BenchmarkError, match=r"another run \(search.seed: 0 -> 1\)"):
        run_benchmark_eval(out, run, other, split="val", limit=2)
    assert {p.name: p.stat().st_mtime_ns for p in (run / "rows").glob("*.json")} == stamp
    label = f"flex N={cfg.search.latents} it={cfg.search.iters}"  # not the paper's settings
    assert metrics["label"] == label
    assert "FLEX, paper" in table and f"{label} (this benchmark)" in table


def test_eval_on_two_ray_workers_matches_the_rows_of_one_process(small_set, tmp_path):
    pytest.importorskip("ray")
    import ray

    from flexgrasp.config import Config
    from flexgrasp.evaluate.benchmark import run_benchmark_eval

    out, _ = small_set
    small = ["search.latents=12", "search.iters=6", "search.keep=3", "search.prune_iters=[3]"]
    cfg = Config().with_overrides([*small, "geometry.sdf_voxel_m=0.02"])
    one = run_benchmark_eval(out, tmp_path / "one", cfg, split="val", limit=3)
    two = run_benchmark_eval(
        out, tmp_path / "two", cfg, split="val", limit=3, workers=2, ray="local"
    )
    assert not ray.is_initialized()  # the local Ray is stopped again
    rows = [
        [json.loads(x) for x in (tmp_path / run / "rows.jsonl").read_text().splitlines()]
        for run in ("one", "two")
    ]
    assert [r["key"] for r in rows[0]] == [r["key"] for r in rows[1]]  # every instance, once
    assert two["instances"] == one["instances"] and (tmp_path / "two" / "table.md").is_file()
    # a worker has 1 torch thread, this process 2: the sums differ in the last bits only
    for a, b in zip(rows[0], rows[1], strict=True):
        assert a["samples"] == b["samples"]
        ma, mb = a.get("metrics", {}), b.get("metrics", {})
        assert ma.get("ground_cm") == pytest.approx(mb.get("ground_cm"), abs=0.05)


def test_cli_bench_build_and_eval_help(tmp_path):
    from typer.testing import CliRunner

    from flexgrasp.cli import app

    args = [
        "bench",
        "build",
        "--out",
        str(tmp_path / "b"),
        "--objects",
        "cubesmall",
        "--receptacles",
        "table",
        "--workers",
        "1",
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "2 of 2 placements at rest" in res.output
    assert (tmp_path / "b" / "dset_info.npz").is_file()
    res = CliRunner().invoke(app, ["eval", "--help"])
    assert res.exit_code == 0
    assert all(s in res.output for s in ("bench", "pose-prior", "grasp-prior"))
    res = CliRunner().invoke(app, ["eval", "bench", "--help"])
    assert res.exit_code == 0
    assert all(s in res.output for s in ("--split", "--limit", "--method", "--ablation"))


def test_run_labels_tell_settings_apart():
    from flexgrasp.config import Config
    from flexgrasp.evaluate.benchmark import run_label

    assert run_label(Config()) == "flex"
    assert run_label(Config().with_overrides(["search.ablation=no_obstacle"])) == "flex-no_obstacle"
    assert run_label(Config().with_preset("fast")) == "flex N=128 it=250"
    assert run_label(Config().with_overrides(["search.hand=left"])) == "flex left hand"
    assert run_label(Config().with_overrides(["search.hand=both"])) == "flex both hands"


def _compartment(inner_width: float) -> trimesh.Trimesh:
    """An open-fronted compartment (floor, back, two sides; 2 cm boards) ``inner_width`` wide
    inside, 0.4 m deep and high, its floor's top at z = 0, its front towards -y."""
    w, t = inner_width, 0.02
    boards = [
        ((w + 2 * t, 0.4, t), (0, 0.2, -t / 2)),
        ((w + 2 * t, t, 0.4), (0, 0.4 + t / 2, 0.2)),
        ((t, 0.4, 0.4), (-(w + t) / 2, 0.2, 0.2)),
        ((t, 0.4, 0.4), ((w + t) / 2, 0.2, 0.2)),
    ]
    parts = []
    for size, at in boards:
        b = trimesh.creation.box(size)
        b.apply_translation(at)
        parts.append(b)
    return trimesh.util.concatenate(parts)


def test_two_hand_room_beside_a_box_in_a_compartment():
    """A 40 cm box: 2 cm from each side wall of a 44 cm compartment leaves no room for a hand
    there (it is found towards the front and back, along y, but the back wall is 5 cm away);
    a 60 cm compartment leaves 10 cm each side; a table leaves all the room there is."""
    from flexgrasp.scene import TWO_HAND_ROOM_M, side_room_m, surface_points, two_hand_room_m

    box = trimesh.creation.box((0.40, 0.30, 0.24))
    box.apply_translation([0.0, 0.2 + 0.025, 0.12])
    v = surface_points(box)
    x = np.array([1.0, 0.0, 0.0])
    for width, expect in ((0.44, 0.02), (0.60, 0.10)):
        sdf = ExactSDF([_compartment(width)], margin_m=0.0)

        def sd(p, sdf=sdf):
            return sdf.query(p)[0]

        for d in (x, -x):  # within the 5 mm step and the 5 mm hit distance
            assert expect - 0.011 <= side_room_m(sd, v, d) <= expect, (width, d)
        room, _ = two_hand_room_m(sd, v)
        assert (room >= TWO_HAND_ROOM_M) == (width == 0.60), width
    assert side_room_m(lambda p: np.full(len(p), 1.0), v, x, reach_m=0.3) == 0.3


def test_check_surroundings_refuses_two_hands_without_room():
    from flexgrasp.benchmark.large import large_objects
    from flexgrasp.scene import Scene, check_surroundings

    for width, refused in ((0.44, True), (0.60, False)):
        box = large_objects()["box40"]
        box.apply_translation([0.0, 0.2 + 0.025 - box.bounds[:, 1].mean(), 0.0])
        shelf = _compartment(width)
        shelf.apply_translation([0, 0, 0.8])
        box.apply_translation([0, 0, 0.8])
        scene = Scene(box, [shelf], name="box", hand="both")
        sdf = ExactSDF(scene.obstacles, margin_m=0.0)

        def sd(p, sdf=sdf):
            return sdf.query(p)[0]

        reason = check_surroundings(scene, sd, hands=2)
        assert (reason is not None and "no room for two hands" in reason) == refused, reason
        assert check_surroundings(scene, sd, hands=1) is None  # one hand: no such need


def test_a_two_handed_object_is_placed_with_room_beside_it():
    """The large set's placements keep room for a hand beside the object's left and right
    sides; without the requirement, a 35 cm box lands against a cupboard's wall."""
    from flexgrasp.benchmark.large import large_objects
    from flexgrasp.benchmark.placement import _hand_room, place_object
    from flexgrasp.benchmark.receptacles import receptacle_by_name
    from flexgrasp.scene import TWO_HAND_ROOM_M

    rec = receptacle_by_name()["cupboard_bottom_left"]
    box = large_objects()["box35"]
    v = np.asarray(box.vertices)
    rooms = {True: [], False: []}
    for seed in range(6):
        for need in (True, False):
            placed = place_object(
                v,
                [v],
                rec,
                "up",
                np.random.default_rng(seed),
                hand_room_m=TWO_HAND_ROOM_M if need else None,
            )
            if placed is not None:
                w = v @ placed.rotation.T + placed.translation
                rooms[need].append(_hand_room(rec, placed.state, w))
    assert rooms[True] and min(rooms[True]) >= TWO_HAND_ROOM_M
    assert min(rooms[False]) < TWO_HAND_ROOM_M

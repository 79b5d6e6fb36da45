"""The FLEX search end to end at small settings: pruning, determinism, outputs, baselines,
ablations, bad input and interruption."""

import json
import math

import numpy as np
import pytest
import torch
import trimesh
from typer.testing import CliRunner

import flexgrasp
from flexgrasp.config import Config
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.metrics import METRIC_KEYS, instance_metrics
from flexgrasp.models import load_body_model
from flexgrasp.posture import POSTURE_METRIC_KEYS
from flexgrasp.scene import DEMO_SCENE, SceneError, load_scene, scene_from_dict
from flexgrasp.search import grasp
from flexgrasp.search.flex import _shrink_param
from flexgrasp.search.problem import LOSS_TERMS, POSTURE_TERMS

SMALL = [
    "search.latents=24",
    "search.iters=24",
    "search.prune_iters=[6,12]",
    "search.keep=4",
    "search.grasp_refine_from_iter=18",
    "search.lr_drop_iter=18",
    "geometry.sdf_voxel_m=0.02",
    "search.ranking_draws=48",
    "search.cmaes_population=6",
    "search.cmaes_generations=3",
]


def small(*more: str) -> Config:
    return Config().with_overrides(SMALL + list(more))


@pytest.fixture(scope="module")
def demo_result(models, demo_scene):
    rows = []
    result = grasp(demo_scene, small(), models=models, progress=rows.append)
    return result, rows


def test_pruning_halves_down_to_keep(demo_result):
    result, rows = demo_result
    survivors = [r["survivors"] for r in rows]
    assert survivors[:6] == [24] * 6 and survivors[6:12] == [12] * 6 and survivors[12:] == [6] * 12
    assert len(result) == 4
    # best first by the search's loss (before the finishing steps, which polish, not choose)
    total = result.losses["search_total"]
    assert np.all(np.diff(total) >= 0) and np.isfinite(total).all()
    assert np.isfinite(result.losses["total"]).all()


def test_one_handed_pool_to_the_end(models, demo_scene):
    """``search.one_hand_final_pool`` = 2: the pruning stops at twice ``search.keep``, and
    the best ``keep`` by the loss are kept after the last iteration (as two hands' pool)."""
    rows = []
    cfg = small("search.prune_iters=[6,12,18]", "search.one_hand_final_pool=2")
    result = grasp(demo_scene, cfg, models=models, progress=rows.append)
    assert [rows[i]["survivors"] for i in (5, 11, 17, 23)] == [24, 12, 8, 8]
    assert len(result) == 4
    total = result.losses["search_total"]
    assert np.all(np.diff(total) >= 0) and np.isfinite(total).all()


def test_start_pool_searches_from_the_best_of_more_draws(models, demo_scene, monkeypatch):
    """``search.start_pool`` = k: k times ``search.latents`` starts are drawn and the search
    begins from the ``latents`` of them with the lowest loss before any step, in draw order;
    ``hand: auto`` shares out the pool, each hand keeping the best of its share."""
    from flexgrasp.search import flex
    from flexgrasp.search.flex import best_starts, draw_starts
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, seeded_mapping_net

    problem = GraspProblem(demo_scene, models, small("search.start_pool=3"))
    net = seeded_mapping_net(problem)
    z, init = draw_starts(problem, 72)
    with torch.no_grad():
        total = problem.evaluate(candidates_from(net(z), init)).total
    chosen, chosen_init = best_starts(problem, net, z, init, 24)
    expected = torch.sort(torch.argsort(total)[:24]).values
    assert torch.equal(chosen, z[expected])
    assert torch.equal(chosen_init.transl_xy, init.transl_xy[expected])
    assert total[expected].max() <= total[torch.argsort(total)[24:]].min()
    assert best_starts(problem, net, z, init, 72)[0] is z  # nothing to choose
    monkeypatch.setattr(flex, "_START_CHUNK", 10)  # judged in parts: the same choice
    assert torch.equal(best_starts(problem, net, z, init, 24)[0], chosen)
    rows = []
    cfg = small("search.start_pool=3")
    result = grasp(demo_scene, cfg, models=models, progress=rows.append)
    assert rows[0]["survivors"] == 24 and len(result) == 4
    auto = grasp(demo_scene, small("search.start_pool=3", "search.hand=auto"), models=models)
    assert sum(auto.info["latents_per_hand"].values()) == 24 and len(auto) == 4


def test_search_lowers_the_loss(demo_result):
    _, rows = demo_result
    assert rows[-1]["best"] < rows[0]["best"]
    assert rows[-1]["hand_match"] < rows[0]["hand_match"]


def test_shrinking_keeps_the_survivors_optimized():
    p = torch.nn.Parameter(torch.arange(12.0).reshape(6, 2))
    opt = torch.optim.Adam([p], lr=0.1)
    p.sum().backward()
    opt.step()
    avg = opt.state[p]["exp_avg"].clone()
    idx = torch.tensor([1, 4])
    q = _shrink_param(opt, p, idx)
    assert opt.param_groups[0]["params"][0] is q
    assert torch.equal(opt.state[q]["exp_avg"], avg[idx])
    before = q.detach().clone()
    q.sum().backward()
    opt.step()
    assert not torch.equal(q.detach(), before)  # the new tensor is the one being optimized


def test_same_seed_same_result_other_seed_other(models, demo_scene, demo_result):
    again = grasp(demo_scene, small(), models=models)
    assert np.array_equal(again.vertices, demo_result[0].vertices)
    other = grasp(demo_scene, small("search.seed=1"), models=models)
    assert not np.allclose(other.vertices, demo_result[0].vertices)


def test_the_samples_measure_the_same_on_one_thread_and_several(demo_result, demo_scene):
    result = demo_result[0]
    obstacles = ExactSDF(demo_scene.obstacles, margin_m=0.0)
    obj = np.asarray(demo_scene.object_mesh.vertices)
    one = instance_metrics(result.vertices, result.faces, obj, obstacles, threads=1)
    assert instance_metrics(result.vertices, result.faces, obj, obstacles, threads=3) == one


def test_result_folder_is_whole_or_absent(demo_result, tmp_path):
    """A save replaces an earlier result whole (no stale samples of a larger run), leaves
    no hidden partial folder, cleans one a killed save left, and never replaces a folder
    that holds something else."""
    import dataclasses

    from flexgrasp.result import ResultError

    result, _ = demo_result
    out = tmp_path / "run"
    result.save(out, preview=False)
    assert (out / "sample_03.ply").is_file()
    (tmp_path / ".run.partial-999999").mkdir()  # what a kill -9 during a save leaves
    fewer = dataclasses.replace(
        result,
        arrays={k: v[:2] for k, v in result.arrays.items()},
        losses={k: v[:2] for k, v in result.losses.items()},
        sample_metrics=result.sample_metrics[:2],
    )
    fewer.save(out, preview=False)
    assert sorted(p.name for p in out.glob("sample_*.ply")) == ["sample_00.ply", "sample_01.ply"]
    assert json.loads((out / "result.json").read_text())["samples_kept"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(ResultError, match="not a flexgrasp result"):
        result.save(other)
    assert (other / "notes.txt").read_text() == "keep me" and len(list(other.iterdir())) == 1


def test_result_folder_is_complete_and_loadable(demo_result, tmp_path):
    result, _ = demo_result
    files = {p.name for p in result.save(tmp_path)}
    expected = {"result.npz", "result.json", "object.ply", "scene.ply", "preview.png"}
    assert expected | {f"sample_{k:02d}.ply" for k in range(4)} <= files
    data = np.load(tmp_path / "result.npz")
    assert data["vertices"].shape == (4, 13718, 3) and data["body_pose"].shape == (4, 33, 3)
    for key in ("right_hand_pose", "hand_vertices", "loss_hand_match", "loss_total", "faces"):
        assert key in data.files
    mesh = trimesh.load(tmp_path / "sample_00.ply")
    assert np.allclose(mesh.vertices, data["vertices"][0], atol=1e-5)
    info = json.loads((tmp_path / "result.json").read_text())
    assert set(METRIC_KEYS) <= set(info["metrics"])
    assert len(info["samples"]) == 4 and set(info["samples"][0]["losses"]) == set(LOSS_TERMS)
    assert {"hand_match", "obstacle_inter", "obstacle_conn", "gaze"} <= set(LOSS_TERMS)
    assert set(POSTURE_METRIC_KEYS) <= set(info["metrics"])
    assert {"balanced", "balance_margin_cm", "reba", "plausible"} <= set(
        info["samples"][0]["metrics"]
    )
    assert info["seed"] == 0 and info["config"]["search"]["latents"] == 24
    assert "torch" in info["versions"] and info["timings"]["total_s"] > 0
    assert info["schema_version"] == 2 and info["conventions"]["backend"] == "anny"
    conventions = info["conventions"]
    assert conventions["up"].startswith("+z") and "phenotype" in conventions["body_shape"]
    assert {"reach_s", "contact_s"} <= set(info["timings"])
    # the parameters re-pose the saved humans: orientations axis-angle, as the body takes them
    body = load_body_model(Config().models)
    with torch.no_grad():
        out = body(
            torch.as_tensor(data["body_pose"]),
            global_orient=torch.as_tensor(data["global_orient"]),
            right_hand_pose=torch.as_tensor(data["right_hand_pose"]),
            transl=torch.as_tensor(data["transl"]),
        )
    assert data["global_orient"].shape == (4, 3) and data["grasp_orient"].shape == (4, 3)
    assert np.abs(out.vertices.numpy() - data["vertices"]).max() < 1e-4
    assert np.abs(out.joints.numpy() - data["joints"]).max() < 1e-4
    assert len(info["joint_names"]) == data["joints"].shape[1]
    # the humans stand on the floor exactly: the final snap uses every vertex
    assert np.abs(data["vertices"][:, :, 2].min(1)).max() < 1e-5
    assert info["metrics"]["ground_cm"] < 1e-3
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "preview.png")[..., :3]
    assert (img.reshape(-1, 3) < 0.9).any(1).mean() > 0.02  # not blank


def test_body_hand_takes_the_grasp_fingers(demo_result):
    result, _ = demo_result
    a = result.arrays
    assert a["right_hand_pose"].shape == (4, 19, 3)
    # the fingers of the body are the grasp's: away from the wrist, hands coincide up to the
    # wrist residual the search left
    assert result.metrics["hand_match_mm"] < 200


@pytest.mark.parametrize("method", ["ranking", "cmaes"])
def test_baseline_methods(models, demo_scene, method):
    result = grasp(demo_scene, small(f"search.method={method}"), models=models)
    assert len(result) == 4 and np.isfinite(result.losses["total"]).all()
    assert result.info["method"] == method


@pytest.mark.parametrize(
    "ablation", ["no_grasp_opt", "no_pose_opt", "no_obstacle", "no_pose_ground"]
)
def test_ablations_run_and_freeze(models, demo_scene, ablation):
    cfg = small(f"search.ablation={ablation}", "search.prune_iters=[]", "search.keep=24")
    result = grasp(demo_scene, cfg, models=models)
    assert len(result) == 24
    if ablation == "no_obstacle":
        assert result.info["config"]["search"]["ablation"] == "no_obstacle"


def test_frozen_variables_stay_put(models, demo_scene):
    from flexgrasp.search.flex import flex_search
    from flexgrasp.search.problem import GraspProblem

    cfg = small("search.ablation=no_pose_opt", "search.prune_iters=[]", "search.keep=24")
    problem = GraspProblem(demo_scene, models, cfg)
    frozen = flex_search(problem).candidates.pose_latent
    free_cfg = small("search.prune_iters=[]", "search.keep=24")
    free = flex_search(GraspProblem(demo_scene, models, free_cfg)).candidates
    # without pose optimization the pose latents are the random MLP's starting outputs
    from flexgrasp.search.start import MappingNet, mapping_heads

    torch.manual_seed(0)
    net = MappingNet(512, 512, mapping_heads(problem))
    z = torch.randn(24, 512, generator=torch.Generator().manual_seed(0))
    start = net(z)["pose_latent"].detach()
    assert torch.allclose(torch.sort(frozen, 0).values, torch.sort(start, 0).values, atol=1e-5)
    assert not torch.allclose(
        torch.sort(free.pose_latent, 0).values, torch.sort(start, 0).values, atol=1e-3
    )


# ------------------------------------------------------------------ bad input
def _scene(obj_pos, obstacles=(), obj=None):
    return scene_from_dict(
        {
            "object": obj or {"grab": "mug", "position": list(obj_pos)},
            "obstacles": list(obstacles),
        }
    )


def test_scene_file_errors(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("object: [unclosed\n")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(bad)
    bad.write_text("object:\n  mesh: nothere.ply\n  position: [0, 0, 1]\n")
    with pytest.raises(SceneError, match="nothere.ply: file not found"):
        load_scene(bad)
    (tmp_path / "broken.ply").write_text("this is not a mesh")
    bad.write_text("object:\n  mesh: broken.ply\n  position: [0, 0, 1]\n")
    with pytest.raises(SceneError, match="broken.ply"):
        load_scene(bad)
    bad.write_text("object:\n  grab: spaceship\n  position: [0, 0, 1]\n")
    with pytest.raises(SceneError, match="unknown GRAB object"):
        load_scene(bad)
    bad.write_text("object:\n  box: [0.05, 0.05, 0.05]\n")
    with pytest.raises(SceneError, match="position"):
        load_scene(bad)
    bad.write_text("obstacles: []\n")
    with pytest.raises(SceneError, match="'object' is missing"):
        load_scene(bad)


def test_scene_units_and_placement(tmp_path):
    (tmp_path / "s.yaml").write_text(
        "units: cm\nobject:\n  box: [6, 6, 10]\n  position: [0, 0, 100]\n"
        "obstacles:\n  - box: [80, 40, 2]\n    position: [0, 0, 94]\n    rotation_deg: [0, 0, 90]\n"
    )
    s = load_scene(tmp_path / "s.yaml")
    assert np.allclose(s.object_center, [0, 0, 1.0]) and np.allclose(
        s.object_mesh.extents, [0.06, 0.06, 0.1]
    )
    assert np.allclose(s.obstacles[0].extents, [0.4, 0.8, 0.02])  # rotated by 90 deg about z


@pytest.mark.parametrize(
    "case, reason",
    [
        ("too_large", "larger than a hand can hold"),
        ("out_of_reach", "out of reach"),
        ("in_closed_box", "enclosed by obstacles"),
        ("inside_obstacle", "inside an obstacle"),
    ],
)
def test_infeasible_scenes_say_why(models, case, reason):
    shell = [  # a closed 0.5 m box of 2 cm walls around (0, 0, 1)
        {"box": [0.5, 0.5, 0.02], "position": [0, 0, 0.75]},
        {"box": [0.5, 0.5, 0.02], "position": [0, 0, 1.25]},
        {"box": [0.02, 0.5, 0.5], "position": [-0.25, 0, 1.0]},
        {"box": [0.02, 0.5, 0.5], "position": [0.25, 0, 1.0]},
        {"box": [0.5, 0.02, 0.5], "position": [0, -0.25, 1.0]},
        {"box": [0.5, 0.02, 0.5], "position": [0, 0.25, 1.0]},
    ]
    scene = {
        "too_large": lambda: _scene((0, 0, 1), obj={"box": [1.0, 0.6, 0.5], "position": [0, 0, 1]}),
        "out_of_reach": lambda: _scene((0, 0, 3.0)),
        "in_closed_box": lambda: _scene((0, 0, 1.0), shell),
        "inside_obstacle": lambda: _scene(
            (0, 0, 1.0), [{"box": [3, 3, 3], "position": [0, 0, 1.5]}]
        ),
    }[case]()
    result = grasp(scene, small(), models=models)
    assert not result.feasible and reason in result.reason
    assert len(result) == 0


def test_unreachable_after_search_is_marked(models):
    # on a 2.1 m high shelf the pre-checks pass, but no body's hand gets to the grasp
    scene = _scene((0, 0.1, 2.1), [{"box": [0.6, 0.4, 0.02], "position": [0, 0.1, 2.04]}])
    result = grasp(scene, small(), models=models)
    assert len(result) == 4
    if not result.feasible:  # at these small settings the reason says so and what to try
        assert "mm apart" in result.reason and "--iters" in result.reason
    for row in result.sample_metrics:
        assert row["feasible"] == (row["hand_match_mm"] <= 20.0)


def test_non_finite_candidates_are_dropped(models, demo_scene, monkeypatch):
    from flexgrasp.search.problem import GraspProblem

    real = GraspProblem.evaluate

    def poisoned(self, c, **kw):
        ev = real(self, c, **kw)
        ev.total = ev.total.clone()
        ev.total[::3] = float("nan")  # a third of the batch goes NaN every iteration
        return ev

    monkeypatch.setattr(GraspProblem, "evaluate", poisoned)
    result = grasp(demo_scene, small(), models=models)
    assert np.isfinite(result.losses["total"]).all() and np.isfinite(result.vertices).all()


def test_interrupted_search_keeps_what_it_had(models, demo_scene, tmp_path):
    def stop(row):
        if row["iter"] == 8:
            raise KeyboardInterrupt

    result = grasp(demo_scene, small(), models=models, progress=stop)
    assert result.interrupted and len(result) == 4 and result.info["iterations"] == 9
    result.save(tmp_path)
    assert json.loads((tmp_path / "result.json").read_text())["interrupted"] is True


def test_config_errors(demo_scene):
    with pytest.raises(flexgrasp.ConfigError, match="search.method"):
        grasp(demo_scene, small("search.method=annealing"))
    with pytest.raises(flexgrasp.ConfigError, match="search.ablation"):
        grasp(demo_scene, small("search.ablation=no_hands"))
    if not torch.cuda.is_available():
        with pytest.raises(flexgrasp.ConfigError, match="no CUDA device"):
            grasp(demo_scene, small("models.device=cuda"))


def test_cli_grasp_and_demo(tmp_path):
    from flexgrasp.cli import app

    scene = tmp_path / "scene.yaml"
    scene.write_text(DEMO_SCENE.read_text())
    args = [
        "--latents",
        "16",
        "--iters",
        "12",
        "--samples",
        "2",
        "--set",
        "search.prune_iters=[6]",
        "--set",
        "geometry.sdf_voxel_m=0.02",
    ]
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["grasp", str(scene), "--out", str(out)] + args)
    assert res.exit_code in (0, 1), res.output  # 1: infeasible at such small settings
    assert "preview.png" in res.output and (out / "result.json").is_file()
    assert "posture: plausible" in res.output and "REBA" in res.output
    assert (out / "sample_01.ply").is_file()
    res = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "demo")] + args)
    assert res.exit_code in (0, 1), res.output
    assert "cupboard_mug" in res.output and (tmp_path / "demo" / "preview.png").is_file()
    res = CliRunner().invoke(app, ["grasp", str(tmp_path / "none.yaml"), "--out", str(out)])
    assert res.exit_code != 0 and isinstance(res.exception, SceneError | SystemExit)


@pytest.mark.parametrize(
    "ablation, zero_obstacle, frozen, ground_prior",
    [
        ("none", False, (), True),
        ("no_obstacle", True, (), True),
        ("no_grasp_opt", False, ("alpha", "grasp_latent"), True),
        ("no_pose_opt", False, ("pose_latent",), True),
        ("no_pose_ground", False, (), False),
    ],
)
def test_the_problem_owns_the_ablation_policy(
    models, demo_scene, ablation, zero_obstacle, frozen, ground_prior
):
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

    problem = GraspProblem(demo_scene, models, small(f"search.ablation={ablation}"))
    assert (problem.weights["obstacle_inter"] == 0.0) == zero_obstacle
    assert problem.weights["obstacle_conn"] == problem.weights["obstacle_inter"]
    assert problem.frozen == frozen and problem.use_ground_prior == ground_prior
    gen = torch.Generator().manual_seed(0)
    net = seeded_mapping_net(problem)
    with torch.no_grad():
        start = candidates_from(
            net(torch.randn(4, 512, generator=gen)), initial_state(problem, 4, gen)
        )
        moved = candidates_from(
            net(torch.randn(4, 512, generator=gen)), initial_state(problem, 4, gen)
        )
        ev = problem.evaluate(problem.freeze(moved, start))
    for name in ("alpha", "grasp_latent", "pose_latent"):
        assert (getattr(moved, name) is getattr(start, name)) == (name in frozen)
    # the total is the problem's weighting of the terms, whatever called evaluate
    total = sum(problem.weights[k] * ev.terms[k] for k in problem.weights)
    assert torch.allclose(ev.total, total)


def test_one_seeded_mapping_net_whatever_came_before(models, demo_scene):
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import seeded_mapping_net

    problem = GraspProblem(demo_scene, models, small())
    a = seeded_mapping_net(problem).fc2.weight
    torch.rand(1000)  # other draws of the global generator
    b = seeded_mapping_net(problem).fc2.weight
    assert torch.equal(a, b)


@pytest.fixture(scope="module")
def posture_runs(models, demo_scene):
    """The small search with every posture term, and with the free-arm or the balance term
    switched off. Both weights are 10x their defaults: in 24 iterations the defaults' effect
    on 8 kept humans is within the noise of one or two samples (seeds 0 and 1 checked)."""
    runs = {}
    for ablation in ("none", "no_free_arm", "no_balance"):
        cfg = small(
            f"search.ablation={ablation}",
            "search.keep=8",
            "search.latents=32",
            "search.w_balance=50",
            "search.w_free_arm=10",
        )
        runs[ablation] = grasp(demo_scene, cfg, models=models)
    return runs


@pytest.mark.parametrize("ablation, term", [("no_free_arm", "free_arm"), ("no_balance", "balance")])
def test_the_free_arm_and_balance_terms_lower_their_measures(posture_runs, ablation, term):
    on, off = posture_runs["none"], posture_runs[ablation]
    # the term, measured on the kept humans whether or not it was optimized: fewer of them
    # with any of it. Not its mean: in 24 iterations one human left off balance outweighs
    # several slightly off (session 32's code: 1 of 8 at 0.14 against 4 of 8 at 1e-4-0.05)
    assert (on.losses[term] > 0).sum() < (off.losses[term] > 0).sum()
    assert off.info["ablation"] == ablation


@pytest.mark.parametrize("term", POSTURE_TERMS)
def test_each_posture_term_pulls_the_pose_towards_less_of_it(models, demo_scene, term):
    # the smaller terms barely move a 24-iteration search; their gradient must still point the
    # pose latents to less of the measure: a step against it lowers it
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

    problem = GraspProblem(demo_scene, models, small())
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        z = torch.randn(256, 512, generator=gen)
        cand = candidates_from(seeded_mapping_net(problem)(z), initial_state(problem, 256, gen))
    before = problem.evaluate(cand).terms[term]
    rows = torch.nonzero(before > 0).squeeze(1)[:32]
    assert len(rows) > 0, f"no starting candidate has any {term}"
    cand = cand.index(rows)
    cand.pose_latent.requires_grad_(True)
    value = problem.evaluate(cand).terms[term]
    value.sum().backward()
    grad = cand.pose_latent.grad
    lowered = []
    for step in (0.3, 0.1, 0.03, 0.01):
        moved = cand.index(slice(None))
        moved.pose_latent = (
            cand.pose_latent - step * grad / grad.norm(dim=1, keepdim=True)
        ).detach()
        with torch.no_grad():
            lowered.append(float(problem.evaluate(moved).terms[term].sum()) < float(value.sum()))
    assert any(lowered)


def _box40_in_a_compartment(inner_width: float, depth: float, height: float):
    """A 40 cm box centred 22 cm deep on the floor of an open-fronted compartment at 0.8 m
    (floor, back and two sides of 2 cm boards; ``inner_width`` wide inside): (box, boards)."""
    from flexgrasp.benchmark.large import large_objects

    w, t = inner_width + 0.04, 0.02
    parts = []
    for size, at in (
        ((w, depth, t), (0, depth / 2, 0.8 - t / 2)),
        ((w, t, height), (0, depth + t / 2, 0.8 + height / 2)),
        ((t, depth, height), (-(w - t) / 2, depth / 2, 0.8 + height / 2)),
        ((t, depth, height), ((w - t) / 2, depth / 2, 0.8 + height / 2)),
    ):
        b = trimesh.creation.box(size)
        b.apply_translation(at)
        parts.append(b)
    box = large_objects()["box40"]
    box.apply_translation([0.0, 0.22 - box.bounds[:, 1].mean(), 0.8])
    return box, parts


def test_two_handed_searches_start_where_the_object_is_in_clear_reach(models):
    """Two hands start in front of an open compartment (a free straight line to the object
    at its height), facing it within the narrower spread; not behind its back board nor
    beside its side walls, where one hand's starts also go."""
    from flexgrasp.scene import Scene
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import clear_reach, initial_state

    box, parts = _box40_in_a_compartment(0.60, 0.45, 0.5)
    scene = Scene(box, parts, name="shelf", hand="both")
    problem = GraspProblem(scene, models, small("search.hand=both"))
    x = float(problem.object_center[0])
    where = torch.tensor([[x, -0.5], [x, 0.9], [x + 0.7, 0.22], [x - 0.7, 0.22]])
    assert clear_reach(problem, where).tolist() == [True, False, False, False]
    init = initial_state(problem, 64, torch.Generator().manual_seed(0))
    assert clear_reach(problem, init.transl_xy).all()
    to_object = problem.object_center[:2] - init.transl_xy
    facing = torch.stack([torch.sin(init.yaw), -torch.cos(init.yaw)], 1)
    cos = (torch.nn.functional.normalize(to_object, dim=1) * facing).sum(1)
    assert (cos >= math.cos(problem.cfg.search.two_hand_yaw_spread_rad) - 1e-5).all()
    one = GraspProblem(Scene(box, parts, name="shelf"), models, small())
    one_hand = initial_state(one, 64, torch.Generator().manual_seed(0))
    assert not clear_reach(one, one_hand.transl_xy).all()


def test_one_handed_searches_can_keep_the_grasp_out_of_the_obstacles(models):
    """``search.one_hand_grasp_obstacle`` reads the obstacle term on the one decoded grasp's
    hand vertices too (mean depth inside the obstacles), with the obstacle term's weight;
    ``no_obstacle`` turns it off with the rest."""
    from flexgrasp.data.objects import load_object
    from flexgrasp.scene import Scene
    from flexgrasp.search.losses import obstacle_intersection_loss
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

    _, parts = _box40_in_a_compartment(0.30, 0.45, 0.3)
    mug = load_object("mug")  # on the compartment's floor, 5 cm from its back board
    mug.apply_translation([0.0, 0.40, 0.8] - np.r_[mug.bounds[:, :2].mean(0), mug.bounds[0, 2]])
    scene = Scene(mug, parts, name="shelf")
    on = small("search.one_hand_grasp_obstacle=true")
    problem = GraspProblem(scene, models, on)
    assert problem.weights["grasp_obstacle"] == on.search.w_grasp_obstacle
    off = on.with_overrides(["search.ablation=no_obstacle"])
    assert GraspProblem(scene, models, off).weights["grasp_obstacle"] == 0
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        z = torch.randn(64, 512, generator=gen)
        cand = candidates_from(seeded_mapping_net(problem)(z), initial_state(problem, 64, gen))
        ev = problem.evaluate(cand)
    expected = obstacle_intersection_loss(problem.obstacle_sd(ev.grasp_vertices))
    assert torch.allclose(ev.terms["grasp_obstacle"], expected)
    assert (expected > 0).any(), "no starting grasp reaches into the compartment's walls"
    i = LOSS_TERMS.index("grasp_obstacle")
    assert torch.allclose(ev.term_matrix[:, i], expected)


def test_the_grasp_obstacle_term_turns_two_grasps_out_of_the_walls(models, demo_scene):
    """Two-handed problems keep the decoded grasps themselves out of the obstacles: the
    term's gradient turns the approach (and the left grasp's own turn) to less of it; one
    hand (the paper's FLEX) has no such term."""
    from flexgrasp.scene import Scene
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

    assert GraspProblem(demo_scene, models, small()).weights["grasp_obstacle"] == 0
    box, parts = _box40_in_a_compartment(0.50, 0.45, 0.5)  # 5 cm beside the box
    scene = Scene(box, parts, name="shelf", hand="both")
    problem = GraspProblem(scene, models, small("search.hand=both"))
    assert problem.weights["grasp_obstacle"] > 0
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        z = torch.randn(128, 512, generator=gen)
        cand = candidates_from(seeded_mapping_net(problem)(z), initial_state(problem, 128, gen))
    before = problem.evaluate(cand).terms["grasp_obstacle"]
    rows = torch.nonzero(before > 0).squeeze(1)[:32]
    assert len(rows) > 0, "no starting grasp is inside the compartment's walls"
    cand = cand.index(rows)
    cand.alpha.requires_grad_(True)
    value = problem.evaluate(cand).terms["grasp_obstacle"]
    value.sum().backward()
    grad = cand.alpha.grad
    lowered = []
    for step in (0.3, 0.1, 0.03):
        moved = cand.index(slice(None))
        moved.alpha = (cand.alpha - step * grad / grad.norm(dim=1, keepdim=True)).detach()
        with torch.no_grad():
            lowered.append(float(problem.evaluate(moved).terms["grasp_obstacle"].sum()))
    assert min(lowered) < float(value.detach().sum())
    # the search's last iterations read every vertex (two_hand_full_body_iters): the full
    # evaluation is differentiable too, and reads the grasps' every hand vertex
    cand.alpha.grad = None
    full = problem.evaluate(cand, full=True)
    assert full.grasp_vertices.shape[1] > 1000  # anny's hand has 1,609
    full.total.sum().backward()
    assert torch.isfinite(cand.alpha.grad).all() and cand.alpha.grad.abs().sum() > 0


def test_posture_terms_are_cheap_to_switch_off(models, demo_scene):
    from flexgrasp.search.problem import GraspProblem

    on = GraspProblem(demo_scene, models, small())
    off = GraspProblem(demo_scene, models, small("search.ablation=no_posture"))
    assert len(POSTURE_TERMS) == 8
    assert all(off.weights[t] == 0 for t in POSTURE_TERMS)
    assert all(on.weights[t] > 0 for t in POSTURE_TERMS)
    crouch = GraspProblem(demo_scene, models, small("search.ablation=no_crouch"))
    assert crouch.weights["crouch"] == 0 and crouch.weights["balance"] > 0
    hang = GraspProblem(demo_scene, models, small("search.ablation=no_free_arm_hang"))
    assert hang.weights["free_arm_hang"] == 0 and hang.weights["free_arm_out"] > 0
    stance = GraspProblem(demo_scene, models, small("search.ablation=no_stance"))
    assert stance.weights["stance"] == 0 and stance.weights["crouch"] > 0
    arms = GraspProblem(demo_scene, models, small("search.ablation=no_free_arm"))
    assert all(arms.weights[t] == 0 for t in ("free_arm", "free_arm_out", "free_arm_hang"))
    # without the flat-feet term the search reads the paper's vertex subset
    assert len(off.search_ids) < len(on.search_ids)


def test_scene_entries_name_a_misspelled_key_and_bad_rotations():
    from flexgrasp.scene import SceneError, scene_from_dict

    base = {"object": {"grab": "mug", "position": [0, 0, 1]}}
    bad = {**base, "obstacles": [{"box": [1, 1, 1], "positon": [0, 2, 0.5]}]}
    with pytest.raises(SceneError, match=r"obstacles\[0\].*'positon'.*did you mean 'position'"):
        scene_from_dict(bad)
    with pytest.raises(SceneError, match="'obstacle'.*did you mean 'obstacles'"):
        scene_from_dict({**base, "obstacle": []})
    with pytest.raises(SceneError, match="'hand' must be one of"):
        scene_from_dict({**base, "hand": "middle"})
    assert scene_from_dict({**base, "hand": "left"}).hand == "left"
    mirror = {"box": [1, 1, 1], "rotation_matrix": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]}
    with pytest.raises(SceneError, match="determinant"):
        scene_from_dict({**base, "obstacles": [mirror]})
    nan = {"box": [1, 1, 1], "rotation_deg": [float("nan"), 0, 0]}
    with pytest.raises(SceneError, match="finite"):
        scene_from_dict({**base, "obstacles": [nan]})
    words = {"box": [1, 1, 1], "rotation_matrix": [["a", 0, 0], [0, 1, 0], [0, 0, 1]]}
    with pytest.raises(SceneError, match="3 rows of 3 numbers"):
        scene_from_dict({**base, "obstacles": [words]})
    assert len(scene_from_dict({**base, "obstacles": [{"box": [1, 1, 1]}]}).obstacles) == 1


def test_a_left_hand_grasps_a_mug_on_the_bodys_left(models):
    """hand: left is the right-hand search in the mirrored scene, reflected back: the left
    hand holds the mug, the right hangs free, and the body's left hand lies on the grasp."""
    import trimesh
    from scipy.spatial import cKDTree

    from flexgrasp.data.objects import load_object
    from flexgrasp.models.mirror import mirror_points
    from flexgrasp.scene import Scene

    mug = load_object("mug")
    mug.apply_translation([0.0, 0.0, 1.0])
    shelf = trimesh.creation.box((0.6, 0.4, 0.04))
    shelf.apply_translation([0.0, 0.0, 1.0 - mug.extents[2] / 2 - 0.02])
    scene = Scene(mug, [shelf], name="left mug", hand="left")
    result = grasp(scene, small("search.keep=4", "search.latents=24"), models=models)
    assert result.info["hand"] == "left" and all(m["hand"] == "left" for m in result.sample_metrics)
    assert result.scene is scene
    body, sk = models.body, models.body.skeleton
    joints, c = result.arrays["joints"], scene.object_center
    left = np.linalg.norm(joints[:, sk.joints["wrist.L"]] - c, axis=1)
    right = np.linalg.norm(joints[:, sk.joints["wrist.R"]] - c, axis=1)
    assert (left < 0.25).all() and (right > left + 0.2).all()
    assert np.abs(result.arrays["right_hand_pose"]).max() == 0  # the free hand at rest
    assert np.abs(result.arrays["left_hand_pose"]).max() > 0
    # the body's left hand (the mirror images of its right-hand vertices) on the grasp's hand,
    # as far as the search measured in the mirrored scene
    with torch.no_grad():
        rest = body(torch.zeros(1, body.num_body_joints, 3)).vertices[0].numpy()
    mirror_of = cKDTree(rest).query(mirror_points(rest))[1]
    sets = body.vertex_sets
    body_hand = result.arrays["vertices"][:, mirror_of[sets.right_hand]]
    grasp_hand = result.arrays["hand_vertices"][:, sets.hand_vertex_ids]
    gap_mm = np.linalg.norm(body_hand - grasp_hand, axis=-1).mean(1) * 1000
    measured = np.array([m["hand_match_mm"] for m in result.sample_metrics])
    assert np.allclose(gap_mm, measured, atol=3.0)
    assert result.info["config"]["search"]["hand"] == "left"


def test_auto_searches_both_hands_and_reports_which_each_human_uses(models, demo_scene):
    """hand: auto splits the latents between the hands, ranks them together, and each kept
    human says which hand holds the object: that hand's wrist is at the object."""
    cfg = small("search.hand=auto", "search.keep=6", "search.latents=24")
    result = grasp(demo_scene, cfg, models=models)
    assert result.info["hand"] == "auto" and len(result) == 6
    kept = result.info["kept_per_hand"]
    hands = [m["hand"] for m in result.sample_metrics]
    assert kept == {"right": hands.count("right"), "left": hands.count("left")}
    assert result.metrics["left_hand_pct"] == pytest.approx(100 * hands.count("left") / 6)
    sk, c = models.body.skeleton, demo_scene.object_center
    for hand, joints in zip(hands, result.arrays["joints"], strict=True):
        own, other = ("wrist.L", "wrist.R") if hand == "left" else ("wrist.R", "wrist.L")
        assert np.linalg.norm(joints[sk.joints[own]] - c) < np.linalg.norm(
            joints[sk.joints[other]] - c
        )
    # the free hand rests; the grasping hand's fingers are posed
    for hand, row_l, row_r in zip(
        hands, result.arrays["left_hand_pose"], result.arrays["right_hand_pose"], strict=True
    ):
        grasping, free = (row_l, row_r) if hand == "left" else (row_r, row_l)
        assert np.abs(free).max() == 0 and np.abs(grasping).max() > 0
    # best first by the search's loss, whichever hand
    assert np.all(np.diff(result.losses["search_total"]) >= 0)
    # each human says where the object lay at its start and at the end
    assert all(
        "start_object_right_cm" in m and "object_right_cm" in m for m in result.sample_metrics
    )
    with pytest.raises(flexgrasp.ConfigError, match="needs search.method=flex"):
        grasp(demo_scene, small("search.hand=auto", "search.method=ranking"), models=models)


def test_the_object_side_and_hand_choice_measures():
    from flexgrasp.metrics import hand_choice, object_right_cm

    # a body at the origin whose right points along -x: an object at x = -0.5 is 50 cm right
    right = object_right_cm(
        np.zeros((2, 2)), np.array([[-1.0, 0], [-2.0, 0]]), np.array([-0.5, 0.3])
    )
    assert np.allclose(right, 50.0)
    rows = [  # at the start: left, its hand; left, the other hand; right; ahead (not counted)
        {"hand": "left", "start_object_right_cm": -40.0, "object_right_cm": -30.0},
        {"hand": "right", "start_object_right_cm": -35.0, "object_right_cm": -20.0},  # across
        {"hand": "right", "start_object_right_cm": 60.0, "object_right_cm": 40.0},
        {"hand": "left", "start_object_right_cm": 10.0, "object_right_cm": 5.0},  # in front
    ]
    got = hand_choice(rows)
    assert got["left_hand_pct"] == 50.0 and got["side_hand_pct"] == pytest.approx(200 / 3)
    assert got["cross_reach_pct"] == 25.0
    assert np.isnan(hand_choice(rows[3:])["side_hand_pct"])


def test_a_two_handed_grasp_keeps_both_palms_on_a_40cm_box(models):
    """hand: both on a 40 cm box on a table (too wide for one hand): one body, two grasps;
    both palms end on the box, the grasps on opposite sides of the body's midline."""
    from flexgrasp.benchmark.large import large_objects
    from flexgrasp.scene import Scene

    box = large_objects()["box40"]
    table = trimesh.creation.box((0.8, 0.6, 0.75))
    table.apply_translation([0.0, 0.0, 0.375])
    box.apply_translation([0.0, 0.0, 0.752])
    one = grasp(Scene(box, [table], name="box"), small(), models=models)
    assert not one.feasible and "hand: both" in one.reason  # one hand: refused, with the fix
    scene = Scene(box, [table], name="box", hand="both")
    cfg = small(
        "search.latents=96",
        "search.iters=160",
        "search.prune_iters=[40,70,100,130]",
        "search.grasp_refine_from_iter=140",
        "search.lr_drop_iter=100",
    )
    rows = []
    result = grasp(scene, cfg, models=models, progress=rows.append)
    assert result.info["hand"] == "both" and all(m["hand"] == "both" for m in result.sample_metrics)
    # the pruning stops at twice keep (two_hand_final_pool): 96 -> 48 -> 24 -> 12 -> 8 (one
    # hand: 6), then the best 4 after the last iteration
    assert [rows[i]["survivors"] for i in (39, 69, 99, 129, 159)] == [96, 48, 24, 12, 8]
    assert len(result) == 4
    best = result.sample_metrics[0]
    assert best["hand_match_mm"] < 20 and best["left_hand_match_mm"] < 20
    assert not best["free_arm_raised"] and not best["free_arm_out"]  # no arm is free
    sk, c = models.body.skeleton, scene.object_center
    joints = result.arrays["joints"][0]
    hand_of = {s: joints[sk.joints[f"hand.{s}"]] for s in "LR"}
    # both hands on the box: each has vertices within 1.5 cm of its surface
    from scipy.spatial import cKDTree

    from flexgrasp.models.base import SEGMENTS

    surface = cKDTree(trimesh.sample.sample_surface(box, 40000, seed=0)[0])  # ~3 mm apart
    verts = result.arrays["vertices"][0]
    for s in "LR":
        hand = verts[sk.segment_of_vertex == SEGMENTS.index(f"hand.{s}")]
        assert surface.query(hand)[0].min() < 0.015, s
    # one each side: the hands lie on opposite sides of the midline, along the hips' axis
    hips = joints[[sk.joints["hip.L"], sk.joints["hip.R"]], :2]
    right = (hips[1] - hips[0]) / np.linalg.norm(hips[1] - hips[0])
    side = [float((hand_of[s][:2] - c[:2]) @ right) for s in "LR"]
    assert side[0] < side[1]
    # both hands' fingers are posed, and the left grasp is saved
    assert np.abs(result.arrays["left_hand_pose"][0]).max() > 0
    assert result.arrays["left_hand_vertices"].shape == result.arrays["hand_vertices"].shape
    assert result.metrics["both_hands_pct"] >= 0


def _a_two_handed_human_at_a_table(models, cfg: Config):
    """A 40 cm box on a table and the first of 8 starting two-handed candidates for it:
    (box, table, the candidate, its vertices (V, 3), the head's vertex mask (V,))."""
    from flexgrasp.scene import Scene
    from flexgrasp.search.problem import GraspProblem
    from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

    box40 = trimesh.creation.box((0.4, 0.3, 0.3))
    box40.apply_translation([0.0, 0.0, 0.90])
    table = trimesh.creation.box((0.8, 0.6, 0.75))
    table.apply_translation([0.0, 0.0, 0.375])
    bare = GraspProblem(Scene(box40, [table], name="box", hand="both"), models, cfg)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        z = torch.randn(8, 512, generator=gen)
        c = candidates_from(seeded_mapping_net(bare)(z), initial_state(bare, 8, gen)).index([0])
        verts = bare.evaluate(c, full=True).vertices[0].numpy()
    head = models.body.skeleton.segment_of_vertex == 0  # SEGMENTS[0]: the head
    return box40, table, c, verts, head


def test_the_two_handed_reach_turns_a_head_out_of_a_board_above_it(models):
    """A two-handed human whose head is 1 cm into a board above it: the reach steps turn the
    neck and head out of the board (search.two_hand_reach_head); with the arms alone the head
    stays where it was."""
    from flexgrasp.geometry.sdf import ExactSDF
    from flexgrasp.scene import Scene
    from flexgrasp.search.finishing import reach_grasp
    from flexgrasp.search.problem import Finish, GraspProblem

    cfg = small("search.hand=both", "search.two_hand_reach_steps=150")
    box40, table, c, verts, head = _a_two_handed_human_at_a_table(models, cfg)
    top = verts[head][verts[head, 2].argmax()]
    board = trimesh.creation.box((0.3, 0.3, 0.02))
    board.apply_translation([top[0], top[1], top[2] - 0.01 + 0.01])
    scene = Scene(box40, [table, board], name="board", hand="both")
    board_sd = ExactSDF([board], margin_m=0.0)

    def head_inside(problem: GraspProblem) -> int:
        with torch.no_grad():
            ev = problem.evaluate(c, full=True)
        done = Finish(arm_offset=reach_grasp(problem, c, ev))
        with torch.no_grad():
            after = problem.evaluate(c, full=True, finish=done).vertices[0].numpy()
        return int((board_sd.query(after[head])[0] < 0).sum())

    before = int((board_sd.query(verts[head])[0] < 0).sum())
    assert before >= 10  # the scalp is sparse: ~15 vertices in its top centimetre
    with_head = head_inside(GraspProblem(scene, models, cfg))
    arms_only = cfg.with_overrides(["search.two_hand_reach_head=false"])
    without = head_inside(GraspProblem(scene, models, arms_only))
    assert without == before  # the arms do not move the head
    assert with_head < before / 4


def test_the_spheres_take_a_head_off_a_board_through_it(models):
    """A 2 cm upright board through a two-handed human's head, 2 cm beside its centre, has
    head vertices on both of its faces: steps on the body's position with the obstacle term
    alone leave the head in the board; with the sphere term (search.w_obstacle_spheres) the
    head comes off it, to the side its centre is on."""
    from flexgrasp.geometry.sdf import ExactSDF
    from flexgrasp.scene import Scene
    from flexgrasp.search.problem import Candidates, GraspProblem

    cfg = small("search.hand=both")
    box40, table, c, verts, head = _a_two_handed_human_at_a_table(models, cfg)
    centre = verts[head].mean(0)
    board = trimesh.creation.box((0.02, 0.4, 0.4))
    board.apply_translation([centre[0] + 0.02, centre[1], centre[2]])
    scene = Scene(box40, [table, board], name="board", hand="both")
    board_sd = ExactSDF([board], margin_m=0.0)

    def head_inside(weight: float) -> tuple[int, float]:
        problem = GraspProblem(
            scene, models, cfg.with_overrides([f"search.w_obstacle_spheres={weight}"])
        )
        xy = c.transl_xy.clone().requires_grad_(True)
        opt = torch.optim.Adam([xy], lr=0.003)
        for _ in range(60):
            moved = Candidates(**{**c.__dict__, "transl_xy": xy})
            terms = problem.evaluate(moved).terms
            loss = 1000 * (terms["obstacle_inter"] + terms["obstacle_spheres"])
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
        with torch.no_grad():
            moved = Candidates(**{**c.__dict__, "transl_xy": xy.detach()})
            after = problem.evaluate(moved, full=True).vertices[0].numpy()
        inside = int((board_sd.query(after[head])[0] < 0).sum())
        return inside, float(xy[0, 0].detach() - c.transl_xy[0, 0])

    # one hand keeps the paper's subset and terms; no obstacle term, no spheres
    assert len(GraspProblem(scene, models, small()).sphere_radii) == 0
    no_obstacle = cfg.with_overrides(["search.ablation=no_obstacle"])
    assert GraspProblem(scene, models, no_obstacle).weights["obstacle_spheres"] == 0
    before = int((board_sd.query(verts[head])[0] < 0).sum())
    alone, _ = head_inside(0.0)
    with_spheres, shift = head_inside(1000.0)
    assert before > 300
    assert alone > before / 2  # the pushes of the two faces cancel
    assert with_spheres < before / 10
    assert shift < -0.05  # away from the board, to the centre's side


def test_two_hands_are_refused_for_a_box_wedged_between_walls(models):
    """A 40 cm box in a 44 cm wide compartment: no room for a hand beside either side, so the
    two-handed search says so before searching."""
    from flexgrasp.scene import Scene

    box, parts = _box40_in_a_compartment(0.44, 0.4, 0.4)
    result = grasp(Scene(box, parts, name="wedged", hand="both"), small(), models=models)
    assert not result.feasible and "no room for two hands" in result.reason, result.reason


def test_auto_takes_two_hands_for_an_object_only_two_can_hold():
    from flexgrasp.benchmark.large import large_objects
    from flexgrasp.data.objects import load_object
    from flexgrasp.scene import Scene, needs_two_hands

    big = large_objects()
    assert needs_two_hands(Scene(big["box40"], [], name="box"))
    assert needs_two_hands(Scene(big["basin38"], [], name="basin"))
    assert not needs_two_hands(Scene(load_object("mug"), [], name="mug"))
    assert not needs_two_hands(Scene(load_object("fryingpan"), [], name="pan"))  # a handle
    wide = trimesh.creation.box((0.7, 0.7, 0.7))  # too large for two hands as well
    assert not needs_two_hands(Scene(wide, [], name="crate"))


def test_an_unjoined_two_handed_search_reports_the_farther_hand():
    """The reason of an infeasible two-handed search names how far the best sample's farther
    hand was: one hand on its grasp does not join the sample."""
    from flexgrasp.search.run import closest_apart_mm

    one = [{"hand_match_mm": 31.0}, {"hand_match_mm": 24.0}]
    both = [
        {"hand_match_mm": 0.6, "left_hand_match_mm": 20.6},
        {"hand_match_mm": 145.3, "left_hand_match_mm": 0.4},
        {"hand_match_mm": 33.6, "left_hand_match_mm": 21.9},
    ]
    assert closest_apart_mm(one) == 24.0
    assert closest_apart_mm(both) == 20.6

"""Body shapes in human units: age, height, weight and gender mapped to anny's sliders and
measured back; bad values named; a child's own reach decides what is out of reach."""

import pytest
import yaml

from flexgrasp.config import MEAN_ADULT_PHENOTYPE, Config
from flexgrasp.errors import ConfigError
from flexgrasp.models.body_shape import age_slider, age_years, anny_phenotype, measure


def test_age_slider_follows_annys_calibration():
    # anny's anchors: slider 0.415 is 11 years, 0.77 is 18, 0.83 is 64
    assert age_slider(11) == pytest.approx(0.415) and age_slider(18) == pytest.approx(0.77)
    for years in (2, 6, 35, 80):
        assert age_years(age_slider(years)) == pytest.approx(years)
    # the embedded mean adult is about 30
    assert 25 < age_years(MEAN_ADULT_PHENOTYPE["age"]) < 35


def test_human_units_are_met_by_the_mesh():
    p = anny_phenotype(MEAN_ADULT_PHENOTYPE, age=35, height_m=1.95, weight_kg=90, gender=0.2)
    m = measure(p)
    assert m.height_m == pytest.approx(1.95, abs=1e-3) and m.mass_kg == pytest.approx(90, abs=0.5)
    assert p["gender"] == 0.2 and m.age_years == pytest.approx(35)
    child = measure(anny_phenotype(MEAN_ADULT_PHENOTYPE, age=6))
    assert 1.0 < child.height_m < 1.3 and child.mass_kg < 35  # a 6-year-old's size


def test_shapes_anny_cannot_make_name_the_range():
    with pytest.raises(ConfigError, match=r"height 1.8 m .* at 6 years .*: 0\.\d\d-1\.\d\d m"):
        anny_phenotype(MEAN_ADULT_PHENOTYPE, age=6, height_m=1.8)
    with pytest.raises(ConfigError, match="age_years"):
        Config().with_overrides(["body.age_years=120"])
    with pytest.raises(ConfigError, match="SMPL-X's shape is its betas"):
        Config().with_overrides(["body.age_years=6", "models.backend=smplx"]).check()


def test_body_option_parses_and_refuses(tmp_path):
    from flexgrasp.cli import SearchOptions, parse_body_option

    assert parse_body_option("age=6, height=1.15") == {"age_years": "6", "height_m": "1.15"}
    with pytest.raises(ConfigError, match="--body takes key=value pairs"):
        parse_body_option("heigth=1.1")
    cfg = SearchOptions(body="age=35,height=1.95,weight=90,gender=0.2").to_config()
    assert (cfg.body.age_years, cfg.body.height_m, cfg.body.weight_kg) == (35, 1.95, 90)
    assert cfg.body.gender == 0.2 and cfg.body.is_set() and not Config().body.is_set()
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"body": {"age_years": 6}}))
    assert Config.from_yaml(path).body.age_years == 6


def test_a_child_is_told_the_high_shelf_is_out_of_reach():
    from flexgrasp.scene import scene_from_dict
    from flexgrasp.search import grasp

    scene = scene_from_dict({"object": {"grab": "mug", "position": [0, 0, 1.8]}})
    child = grasp(scene, Config().with_overrides(["body.age_years=6"]))
    assert not child.feasible
    assert "out of reach" in child.reason and "6 years" in child.reason, child.reason
    # the same object, checked for the mean adult before any model loads, is within reach
    from flexgrasp.scene import check_object

    assert check_object(scene) is None


def test_a_scene_may_ask_for_a_body_and_the_configuration_wins():
    from flexgrasp.scene import SceneError, scene_from_dict
    from flexgrasp.search.run import with_scene_body

    base = {"object": {"grab": "mug", "position": [0, 0, 1.8]}}
    scene = scene_from_dict({**base, "body": {"age_years": 6, "gender": 1}})
    assert scene.body == {"age_years": 6, "gender": 1.0}
    cfg = with_scene_body(Config().with_overrides(["body.gender=0"]), scene)
    assert cfg.body.age_years == 6 and cfg.body.gender == 0  # the configuration's own value
    with pytest.raises(SceneError, match="'age'.*did you mean 'age_years'"):
        scene_from_dict({**base, "body": {"age": 6}})
    with pytest.raises(SceneError, match="body.height_m"):
        scene_from_dict({**base, "body": {"height_m": 7}})


def test_a_population_shares_the_kept_samples_among_drawn_bodies(tmp_path):
    import json

    import numpy as np

    from flexgrasp.models.body_shape import sample_population
    from flexgrasp.scene import DEMO_SCENE
    from flexgrasp.search import grasp
    from flexgrasp.viewer.export import Z_UP_TO_Y_UP
    from flexgrasp.viewer.rigged import export_rigged, skinned_vertices

    assert sample_population(3, seed=4) == sample_population(3, seed=4)  # seeded
    tiny = ["search.latents=6", "search.iters=4", "search.prune_iters=[]", "search.keep=3"]
    tiny += ["geometry.sdf_voxel_m=0.03", "search.reach_steps=2", "search.contact_steps=2"]
    cfg = Config().with_overrides([*tiny, "body.population=3"])
    result = grasp(DEMO_SCENE, cfg)
    assert len(result) == 3 and [p["kept"] for p in result.info["population"]] == [1, 1, 1]
    result.save(tmp_path, preview=False)
    info = json.loads((tmp_path / "result.json").read_text())
    heights = [s["body_shape"]["height_m"] for s in info["samples"]]
    assert len(set(heights)) == 3 and info["conventions"]["body_shape"] == "per sample"
    # each sample's rigged file is its own body
    saved = np.load(tmp_path / "result.npz")["vertices"]
    for k, path in enumerate(export_rigged(tmp_path, out_dir=tmp_path / "rig")):
        up = saved[k] @ Z_UP_TO_Y_UP[:3, :3].T
        assert np.abs(skinned_vertices(path) - up).max() < 1e-3
    with pytest.raises(ConfigError, match="cannot exceed search.keep"):
        Config().with_overrides([*tiny, "body.population=4"]).check()
    with pytest.raises(ConfigError, match="leave age"):
        Config().with_overrides([*tiny, "body.population=2", "body.age_years=6"]).check()

import pytest
from typer.testing import CliRunner

from flexgrasp.cli import app
from flexgrasp.config import Config
from flexgrasp.errors import ConfigError


def test_paper_defaults():
    c = Config()
    assert (c.search.latents, c.search.iters, c.search.keep) == (500, 500, 16)
    assert (c.search.w_hand_match, c.search.w_obstacle, c.search.w_gaze) == (20.0, 1000.0, 0.01)
    assert c.search.prune_iters == [100, 150, 200, 250, 300]
    assert c.geometry.obstacle_margin_m == 0.005 and c.eval.sigma == 1e-6


def test_yaml_and_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("search:\n  iters: 200\nmodels:\n  backend: smplx\n")
    c = Config.from_yaml(p).with_overrides(["search.latents=64", "geometry.sdf_voxel_m=0.02"])
    assert (c.search.iters, c.search.latents, c.models.backend) == (200, 64, "smplx")
    assert c.geometry.sdf_voxel_m == 0.02
    assert Config().search.latents == 500  # overrides do not leak into defaults
    with pytest.raises(ConfigError, match="unknown key 'search.itres'"):
        Config().with_overrides(["search.itres=3"])
    with pytest.raises(ConfigError, match="must be a number"):
        Config().with_overrides(["search.iters=many"])
    p.write_text("searhc: {}\n")
    with pytest.raises(ConfigError, match="unknown section"):
        Config.from_yaml(p)
    with pytest.raises(ConfigError, match="not found"):
        Config.from_yaml(tmp_path / "none.yaml")


def test_cli_help_lists_subcommands():
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0
    assert all(c in result.output for c in ("demo", "grasp", "info", "train", "eval"))

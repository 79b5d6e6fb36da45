from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexgrasp.cli import app
from flexgrasp.config import Config
from flexgrasp.errors import ConfigError
from flexgrasp.search import Models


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
    with pytest.raises(ConfigError, match="must be an integer"):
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


def test_choices_are_checked_where_they_are_set():
    with pytest.raises(ConfigError, match="search.method' must be one of"):
        Config().with_overrides(["search.method=flx"])
    with pytest.raises(ConfigError, match="models.backend' must be one of"):
        Config().with_overrides(["models.backend=smpl"])
    cfg = Config()
    cfg.search.ablation = "no_hands"  # set behind the configuration's back
    with pytest.raises(ConfigError, match="'search.ablation' must be one of"):
        cfg.check()


@pytest.mark.parametrize(
    "args",
    [
        ["grasp", "scene.yaml", "--out", "o", "--method", "flx"],
        ["demo", "--ablation", "no_hands"],
        ["eval", "bench", "b", "--out", "o", "--split", "train"],
        ["export", "folder", "--format", "fbx"],
    ],
)
def test_cli_rejects_bad_choices_before_loading(args, monkeypatch):
    monkeypatch.setattr(Models, "load", _no_loading)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "Invalid value" in result.output


def test_cli_checks_values_before_loading(monkeypatch):
    monkeypatch.setattr(Models, "load", _no_loading)
    for args in (["demo", "--latents", "0"], ["info", "--set", "search.method=flx"]):
        result = CliRunner().invoke(app, args)
        assert isinstance(result.exception, ConfigError), result.output


def _no_loading(cfg):
    raise AssertionError("models were loaded before the options were checked")


def test_cli_version_and_required_training_folder():
    import flexgrasp

    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and flexgrasp.__version__ in result.output
    for cmd in ("pose-prior", "grasp-prior"):
        result = CliRunner().invoke(app, ["train", cmd])
        assert result.exit_code == 2 and "--out" in result.output  # never the shipped files


def test_presets():
    from flexgrasp.config import PRESETS, Config
    from flexgrasp.errors import ConfigError

    fast = Config().with_preset("fast")
    for key, value in PRESETS["fast"].items():
        section, name = key.split(".")
        assert getattr(getattr(fast, section), name) == value
    fast.check()
    assert Config().with_preset("paper") == Config()
    assert Config().search.latents == 500  # the paper's defaults are untouched
    with pytest.raises(ConfigError, match="unknown preset"):
        Config().with_preset("turbo")


def test_cli_preset_then_overrides():
    from flexgrasp.cli import SearchOptions
    from flexgrasp.config import Preset

    cfg = SearchOptions(preset=Preset.fast, set_=["search.iters=90"], latents=64).to_config()
    assert (cfg.search.iters, cfg.search.latents, cfg.geometry.sdf_voxel_m) == (90, 64, 0.015)


def test_exit_statuses(tmp_path, monkeypatch, capsys):
    """2 for a user's error, 4 with one line and a saved traceback for a bug (the whole
    traceback only with --debug), 3 for an interruption."""
    import subprocess
    import sys

    from flexgrasp import cli

    args = ["grasp", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]
    cmd = [sys.executable, "-m", "flexgrasp.cli", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "not found" in done.stdout + done.stderr
    assert "Traceback" not in done.stdout + done.stderr

    def boom():
        raise RuntimeError("a bug\nsecond line")

    monkeypatch.setattr(cli, "app", boom)
    monkeypatch.setattr(sys, "argv", ["flexgrasp", "grasp"])
    with pytest.raises(SystemExit) as exit_:
        cli.main()
    out = capsys.readouterr().out
    assert exit_.value.code == 4 and "Traceback" not in out and "second line" not in out
    saved = Path(out.split("traceback saved to ")[1].split()[0])
    assert "RuntimeError: a bug" in saved.read_text()
    monkeypatch.setattr(sys, "argv", ["flexgrasp", "--debug", "grasp"])
    with pytest.raises(SystemExit):
        cli.main()
    assert "Traceback" in capsys.readouterr().out

    def interrupt():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "app", interrupt)
    with pytest.raises(SystemExit) as exit_:
        cli.main()
    assert exit_.value.code == 3

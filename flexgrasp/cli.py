"""The flexgrasp command line: ``flexgrasp --help`` lists the subcommands."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.console import Console

from flexgrasp.config import Config
from flexgrasp.errors import FlexgraspError

app = typer.Typer(
    name="flexgrasp",
    help="Full-body humans grasping objects in scenes (FLEX, CVPR 2023), offline on a CPU.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()


def _load_config(config: Path | None, overrides: list[str] | None) -> Config:
    cfg = Config.from_yaml(config) if config else Config()
    return cfg.with_overrides(overrides)


@app.command()
def demo(
    out: Path = typer.Option(Path("demo_out"), help="Output folder."),
    config: Path | None = typer.Option(None, help="YAML configuration file."),
    set_: list[str] = typer.Option([], "--set", help="Override, e.g. --set models.backend=anny."),
    seed: int = typer.Option(0, help="Random seed of the pose."),
) -> None:
    """Run the most complete pipeline on the embedded defaults and say where to look.

    For now: build the default body and hand models, pose the body in a reaching posture
    within the anatomical joint limits, pose the paired hand on its right wrist, check that
    the two hands coincide, and write the meshes (PLY) with a summary (JSON).
    """
    from flexgrasp.demo import run_demo

    cfg = _load_config(config, set_)
    t0 = time.perf_counter()
    with console.status("building the human models (the first run builds anny's cache, 1-2 min)"):
        summary = run_demo(cfg, out, seed=seed)
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    console.print(f"[bold]flexgrasp demo[/bold] ({cfg.models.backend} backend, seed {seed})")
    for key, value in summary.items():
        if key != "files":
            console.print(f"  {key}: {value}")
    console.print("  wrote:")
    for f in summary["files"]:
        console.print(f"    {f}")


@app.command()
def info(
    config: Path | None = typer.Option(None, help="YAML configuration file."),
    set_: list[str] = typer.Option([], "--set", help="Override, e.g. --set search.iters=300."),
) -> None:
    """Print the effective configuration (paper defaults plus overrides) as JSON."""
    cfg = _load_config(config, set_)
    console.print_json(json.dumps(cfg.to_dict()))


def main() -> None:
    try:
        app()
    except FlexgraspError as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()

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


train_app = typer.Typer(help="Rebuild the embedded priors from a seed.", no_args_is_help=True)
app.add_typer(train_app, name="train")


@train_app.command("pose-prior")
def train_pose_prior_cmd(
    out: Path | None = typer.Option(None, help="Output folder (default: the package's data)."),
    seed: int = typer.Option(0, help="Random seed of the corpus and the training."),
    per_family: int = typer.Option(1200, help="Accepted poses per posture family."),
    vae_epochs: int = typer.Option(300, help="Epochs of the pose VAE."),
    pgp_epochs: int = typer.Option(600, help="Epochs of the pose-ground prior."),
    mocap: bool = typer.Option(True, help="Add the retargeted DeepMimic clips."),
    corpus: Path | None = typer.Option(None, help="Reuse a corpus file instead of building."),
    penetration_weight: float = typer.Option(
        0.0, help="VAE penalty on self-penetration of decoded N(0, I) samples (e.g. 1e4)."
    ),
) -> None:
    """Build the anny pose corpus and train the pose VAE and the pose-ground prior."""
    from flexgrasp.models.anny_model import AnnyBody
    from flexgrasp.train.pose_prior import DATA_DIR, PosePriorTraining, train_pose_prior

    cfg = PosePriorTraining(
        seed=seed, per_family=per_family, vae_epochs=vae_epochs, pgp_epochs=pgp_epochs,
        use_mocap=mocap, penetration_weight=penetration_weight,
    )  # fmt: skip
    paths = train_pose_prior(AnnyBody(), cfg, out or DATA_DIR, log=console.print,
                             corpus_path=corpus)  # fmt: skip
    for name, path in paths.items():
        console.print(f"  {name}: {path}")


@train_app.command("grasp-prior")
def train_grasp_prior_cmd(
    out: Path | None = typer.Option(None, help="Output folder (default: the package's data)."),
    seed: int = typer.Option(0, help="Random seed of the synthesis and the training."),
    per_object: int = typer.Option(128, help="Grasps attempted per training object."),
    epochs_coarse: int = typer.Option(40, help="Epochs of CoarseNet."),
    epochs_refine: int = typer.Option(8, help="Epochs of RefineNet."),
    penetration_weight: float = typer.Option(0.0, help="Weight of the hand-in-object loss."),
    grasps: Path | None = typer.Option(None, help="Reuse a synthesized grasp set."),
) -> None:
    """Synthesize anny grasps on the GRAB training objects and train the grasp prior."""
    from flexgrasp.models.anny_model import AnnyHand
    from flexgrasp.train.grasp_prior import (
        DATA_DIR,
        GraspNetTraining,
        GraspPriorTraining,
        train_grasp_prior,
    )

    path = train_grasp_prior(
        AnnyHand(), GraspPriorTraining(seed=seed, per_object=per_object),
        GraspNetTraining(seed=seed, epochs_coarse=epochs_coarse, epochs_refine=epochs_refine,
                         penetration_weight=penetration_weight),  # fmt: skip
        out or DATA_DIR, log=console.print, grasps_path=grasps,
    )  # fmt: skip
    console.print(f"  grasp prior: {path}")


eval_app = typer.Typer(help="Measure priors and results.", no_args_is_help=True)
app.add_typer(eval_app, name="eval")


@eval_app.command("pose-prior")
def eval_pose_prior_cmd(
    out: Path = typer.Option(Path("out/eval_pose_prior"), help="Output folder."),
    samples: int = typer.Option(1000, help="Samples drawn from N(0, I)."),
    seed: int = typer.Option(0, help="Random seed of the samples."),
    prior: Path | None = typer.Option(None, help="Pose prior file (default: shipped)."),
    pose_ground: Path | None = typer.Option(None, help="Pose-ground prior file."),
    corpus: Path | None = typer.Option(None, help="Corpus file (default: shipped)."),
) -> None:
    """Plausibility of pose-prior samples: limits, self-penetration, balance, families."""
    from flexgrasp.evaluate.pose_prior import evaluate_pose_prior
    from flexgrasp.models.anny_model import AnnyBody
    from flexgrasp.priors.pose_ground import PoseGroundMLP
    from flexgrasp.priors.vposer import PoseVAE

    metrics = evaluate_pose_prior(
        AnnyBody(), out,
        prior=PoseVAE.from_file(prior) if prior else None,
        pgp=PoseGroundMLP.from_file(pose_ground) if pose_ground else None,
        corpus_path=corpus, samples=samples, seed=seed,
    )  # fmt: skip
    console.print_json(json.dumps(metrics))
    console.print(f"wrote {out / 'metrics.json'} and {out / 'samples.png'}")


@eval_app.command("grasp-prior")
def eval_grasp_prior_cmd(
    out: Path = typer.Option(Path("out/eval_grasp_prior"), help="Output folder."),
    directions: int = typer.Option(32, help="Approach directions per held-out object."),
    seed: int = typer.Option(0, help="Random seed of rolls and latents."),
    prior: Path | None = typer.Option(None, help="Grasp prior file (default: shipped)."),
    hold: bool = typer.Option(True, help="Run the MuJoCo hold test."),
) -> None:
    """Contact, penetration, thumb opposition, direction error, diversity and hold rate of
    the grasp prior on the held-out GRAB objects."""
    from flexgrasp.evaluate.grasp_prior import evaluate_grasp_prior
    from flexgrasp.models.anny_model import AnnyHand
    from flexgrasp.priors.grabnet import load_grasp_prior
    from flexgrasp.train.grasp_prior import GRASP_PRIOR_FILE

    model = load_grasp_prior(prior or GRASP_PRIOR_FILE, AnnyHand())
    metrics = evaluate_grasp_prior(model, out, directions=directions, seed=seed, hold=hold)
    console.print_json(json.dumps({k: v for k, v in metrics.items() if k != "per_object"}))
    console.print(f"wrote {out / 'metrics.json'} and {out / 'grasps.png'}")


def main() -> None:
    try:
        app()
    except FlexgraspError as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()

"""The flexgrasp command line: ``flexgrasp --help`` lists the subcommands.

Every option is checked before any model loads (choices by typer, values by
:meth:`Config.check`). The commands import what they run inside their bodies, so that
``flexgrasp --help`` answers without loading torch.
"""

from __future__ import annotations

import functools
import inspect
import json
import os
import sys
import tempfile
import time
import traceback
import typing
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import typer
from rich.console import Console

from flexgrasp.config import Ablation, Config, Hand, Preset, SearchMethod
from flexgrasp.data import DEMO_SCENE, GRASP_PRIOR_FILE
from flexgrasp.errors import ConfigError, FlexgraspError
from flexgrasp.version import __version__

app = typer.Typer(
    name="flexgrasp",
    help="Full-body humans grasping objects in scenes (FLEX, CVPR 2023), offline on a CPU.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()

#: exit statuses (``flexgrasp --help``)
EXIT_OK, EXIT_INFEASIBLE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_UNEXPECTED = 0, 1, 2, 3, 4


def _version(value: bool) -> None:
    if value:
        console.print(f"flexgrasp {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="On an unexpected error, print the whole traceback."
    ),
) -> None:
    """Full-body humans grasping objects in scenes (FLEX, CVPR 2023), offline on a CPU.

    Exit status: 0 done, 1 infeasible scene (the reason is printed), 2 a usage or input error
    (what to fix is printed), 3 interrupted (what was reached is kept), 4 an unexpected error
    (one line, and the file its traceback was saved to).
    """


def _load_config(config: Path | None, overrides: list[str] | None) -> Config:
    cfg = Config.from_yaml(config) if config else Config()
    return cfg.with_overrides(overrides)


class Device(StrEnum):
    cpu = "cpu"
    cuda = "cuda"


class ExportFormat(StrEnum):
    glb = "glb"
    ply = "ply"
    obj = "obj"


class Furniture(StrEnum):
    boxes = "boxes"
    sh3d = "sh3d"
    all = "all"
    none = "none"


class ObjectSet(StrEnum):
    grab = "grab"
    sh3d = "sh3d"
    all = "all"
    large = "large"


class HandSide(StrEnum):
    right = "right"
    left = "left"


class Split(StrEnum):
    val = "val"
    test = "test"


@dataclass
class SearchOptions:
    """The options every search command shares (``grasp``, ``demo``, ``eval bench``); those
    left out keep the configuration's values (the paper's defaults)."""

    preset: Preset | None = None
    samples: int | None = None
    latents: int | None = None
    iters: int | None = None
    seed: int | None = None
    method: SearchMethod | None = None
    ablation: Ablation | None = None
    hand: Hand | None = None
    device: Device | None = None
    config: Path | None = None
    set_: list[str] = field(default_factory=list)
    body: str | None = None
    population: int | None = None

    def to_config(self) -> Config:
        """The configuration file (or the defaults), the preset, the ``--set`` overrides,
        then the named options; checked before anything loads."""
        cfg = _load_config(self.config, [])
        if self.preset is not None:
            cfg = cfg.with_preset(self.preset.value)
        cfg = cfg.with_overrides(self.set_)
        named = {
            "search.keep": self.samples,
            "search.latents": self.latents,
            "search.iters": self.iters,
            "search.seed": self.seed,
            "search.method": self.method,
            "search.ablation": self.ablation,
            "search.hand": self.hand,
            "models.device": self.device,
        }
        for key, value in named.items():
            if value is not None:
                cfg.set(key, value.value if isinstance(value, StrEnum) else value, "option")
        for key, value in parse_body_option(self.body).items():
            cfg.set(f"body.{key}", value, "--body")
        if self.population is not None:
            cfg.set("body.population", self.population, "--population")
        cfg.check()
        return cfg


#: --body's short names for the body section's keys
_BODY_KEYS = {"age": "age_years", "height": "height_m", "weight": "weight_kg", "gender": "gender"}


def parse_body_option(text: str | None) -> dict[str, str]:
    """``age=6,height=1.15`` -> {"age_years": "6", "height_m": "1.15"} (values checked when
    set); the body section's own key names work too."""
    if not text:
        return {}
    out = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        name = _BODY_KEYS.get(key, key)
        if not sep or name not in _BODY_KEYS.values():
            raise ConfigError(
                f"--body takes key=value pairs of {', '.join(_BODY_KEYS)} (years, metres, kg, "
                f"0 male - 1 female), e.g. --body age=35,height=1.95; got '{item.strip()}'"
            )
        out[name] = value.strip()
    return out


_SEARCH_OPTIONS = {
    "preset": typer.Option(
        None, "--preset", help="paper (default: the paper's settings) or fast (~3x faster)."
    ),
    "samples": typer.Option(None, "--samples", help="Samples kept (K; default 16)."),
    "latents": typer.Option(None, "--latents", help="Latent vectors searched (N; default 500)."),
    "iters": typer.Option(None, "--iters", help="Iterations (default 500)."),
    "seed": typer.Option(None, "--seed", help="Random seed (default 0)."),
    "method": typer.Option(None, "--method", help="Search method (default flex)."),
    "ablation": typer.Option(None, "--ablation", help="Leave a part out (default none)."),
    "hand": typer.Option(
        None,
        "--hand",
        help="The grasping hand: right, left, auto (either, searched and ranked together) "
        "or both (a two-handed grasp); default: the scene's hand:, else right.",
    ),
    "device": typer.Option(None, "--device", help="cpu (default) or cuda."),
    "config": typer.Option(None, "--config", help="YAML configuration file."),
    "set_": typer.Option([], "--set", help="Override, e.g. --set search.w_gaze=0.1."),
    "body": typer.Option(
        None,
        "--body",
        help="Body shape in human units (anny): age=6,height=1.15,weight=20,gender=0.2 "
        "(years, metres, kg, 0 male - 1 female); unset keys keep the mean adult's.",
    ),
    "population": typer.Option(
        None,
        "--population",
        help="Draw N body shapes (ages 5-80, anny's WHO-calibrated heights and weights) and "
        "share the kept samples among them.",
    ),
}


def with_search_options(command):
    """Give ``command`` the shared search options: they are appended to its parameters and
    reach it as one ``opts: SearchOptions``."""
    sig = inspect.signature(command)
    own = [p for p in sig.parameters.values() if p.name != "opts"]
    hints = {k: v for k, v in command.__annotations__.items() if k != "opts"}
    types = typing.get_type_hints(SearchOptions)
    extra = [
        inspect.Parameter(
            name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=types[name]
        )
        for name, default in _SEARCH_OPTIONS.items()
    ]

    @functools.wraps(command)
    def wrapper(**kwargs):
        opts = SearchOptions(**{name: kwargs.pop(name) for name in _SEARCH_OPTIONS})
        return command(opts=opts, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=own + extra)
    wrapper.__annotations__ = {**hints, **{name: types[name] for name in _SEARCH_OPTIONS}}
    return wrapper


def _run_grasp(scene_path: Path, out: Path, cfg: Config) -> int:
    """Run the search with a progress bar, write the output folder, print where to look."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from flexgrasp.scene import MAX_REACH_HEIGHT_M, check_object, load_scene
    from flexgrasp.search import Models, grasp
    from flexgrasp.search.run import with_scene_body

    s = cfg.search
    scene = load_scene(scene_path)
    models = None  # an object no hand can take is reported without loading any model
    # a body of its own shape is checked against its own reach by grasp(), once built
    shaped = cfg.body.is_set() or bool(scene.body)
    if check_object(scene, None if shaped else MAX_REACH_HEIGHT_M) is None:
        run_cfg = with_scene_body(cfg, scene)
        if not run_cfg.body.population:  # a population loads one body per shape, later
            with console.status("loading the human models and priors (anny's first run: 1-2 min)"):
                models = Models.load(run_cfg)
    total = {"flex": s.iters, "ranking": s.ranking_draws, "cmaes": s.cmaes_generations}[s.method]
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("best {task.fields[best]:.4f}  survivors {task.fields[survivors]}"),
        TimeElapsedColumn(),
    ]
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task(
            f"{s.method} ({scene.name})", total=total, best=float("nan"), survivors=s.latents
        )

        def progress(row: dict) -> None:
            done = row["iter"] if s.method == "ranking" else row["iter"] + 1
            bar.update(task, completed=done, best=row["best"], survivors=row["survivors"])

        bar.update(task, description=f"preparing {scene.name}")
        result = grasp(scene, cfg, models=models, progress=progress)
        bar.update(task, description=f"{s.method} ({scene.name})")
    with console.status("writing meshes, metrics and the preview"):
        files = result.save(out)
    m = result.metrics
    if result.interrupted:
        console.print("[yellow]interrupted[/yellow]: kept what the search had reached")
    if not result.feasible:
        console.print(f"[red]infeasible[/red]: {result.reason}")
    if len(result):
        console.print(
            f"{len(result)} samples, {result.info['timings']['total_s']:.1f} s: "
            f"object contact {m['obj_contact_pct']:.2f} %, object penetration "
            f"{m['obj_penet_pct']:.2f} %, obstacle penetration {m['obst_penet_pct']:.2f} %, "
            f"ground {m['ground_cm']:.2f} cm, hands {m['hand_match_mm']:.1f} mm apart, "
            f"diversity {m['div_samp_cm']:.1f} cm"
        )
        console.print(
            f"posture: plausible {m['plausible_pct']:.0f} % (best sample "
            f"{'yes' if m['top1_plausible_pct'] else 'no'}), balanced {m['balanced_pct']:.0f} %, "
            f"free arm raised {m['free_arm_raised_pct']:.0f} %, needless tiptoes "
            f"{m['needless_toes_pct']:.0f} %, needless crouch {m['needless_crouch_pct']:.0f} %, "
            f"free arm out {m['free_arm_out_pct']:.0f} %, "
            f"free hand held up {m.get('free_arm_lifted_pct', float('nan')):.0f} %, "
            f"wide stance {m.get('wide_stance_pct', float('nan')):.0f} %, "
            f"REBA {m['reba_mean']:.1f}"
        )
        hands = [s.get("hand", "right") for s in result.sample_metrics]
        if "left_hand_match_mm" in m:  # two hands
            console.print(
                f"two hands: left hand {m['left_hand_match_mm']:.1f} mm from its grasp, both "
                f"within 10 mm in {m['both_hands_pct']:.0f} %"
            )
        elif "left" in hands:
            console.print(
                f"hands: {hands.count('left')} of {len(hands)} grasp with the left hand, "
                f"{m.get('cross_reach_pct', float('nan')):.0f} % reach across the body"
            )
    console.print(
        f"wrote {out}/: "
        + ", ".join(sorted({p.name for p in files if not p.name.startswith("sample_")}))
        + (f", sample_00..{len(result) - 1:02d}.ply" if len(result) else "")
    )
    if len(result):
        console.print(f"look at {out / 'preview.png'}")
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if result.feasible else EXIT_INFEASIBLE


@app.command("grasp")
@with_search_options
def grasp_cmd(
    scene: Path = typer.Argument(..., help="Scene YAML (object, obstacles, units)."),
    out: Path = typer.Option(..., "--out", help="Output folder."),
    opts: SearchOptions | None = None,
) -> None:
    """Generate humans grasping the scene's object with the right hand (FLEX search).

    Writes result.npz, result.json, sample_NN.ply, object.ply, scene.ply and preview.png.
    Exit status 1 when the scene is infeasible (the reason is printed and in result.json), 3
    when interrupted (the samples reached so far are written).
    """
    raise typer.Exit(_run_grasp(scene, out, opts.to_config()))


@app.command()
@with_search_options
def demo(
    out: Path = typer.Option(Path("demo_out"), help="Output folder."),
    opts: SearchOptions | None = None,
) -> None:
    """Run the search on the embedded default scene (a mug on a cupboard shelf) with the
    embedded anny models and priors, and say where to look."""
    cfg = opts.to_config()
    console.print(f"scene: {DEMO_SCENE}")
    raise typer.Exit(_run_grasp(DEMO_SCENE, out, cfg))


@app.command("batch")
@with_search_options
def batch_cmd(
    inputs: list[str] | None = typer.Argument(
        None, help="Scene files, folders of them, glob patterns or JSONL job files."
    ),
    out: Path = typer.Option(..., "--out", help="Output folder of the batch."),
    workers: int = typer.Option(1, "--workers", min=1, help="Workers (models loaded once each)."),
    ray: str | None = typer.Option(
        None,
        "--ray",
        help="local (start Ray here), auto (join a cluster started on this machine, else "
        "local) or a cluster ADDRESS; default: in this process with --workers 1, local above.",
    ),
    cpus_per_worker: float = typer.Option(
        1.0, "--cpus-per-worker", min=0.01, help="CPUs (Ray resources, torch threads) per worker."
    ),
    bench: Path | None = typer.Option(None, "--bench", help="Jobs from a benchmark folder."),
    split: Split = typer.Option(Split.val, help="Its split (with --bench)."),
    limit: int | None = typer.Option(None, min=1, help="Only the first N jobs."),
    opts: SearchOptions | None = None,
) -> None:
    """Many scenes: one result folder (DIR/results/JOB) and one index row (DIR/index.jsonl)
    per job, on this machine or a Ray cluster. A rerun skips the jobs already done and runs
    the failed ones again. Exit status 1 when a job failed (its row holds the error), 3 when
    interrupted."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from flexgrasp.batch import collect_jobs, run_batch

    cfg = opts.to_config()
    jobs = collect_jobs(list(inputs or []), bench, split.value, limit)
    if ray is None and workers > 1:
        ray = "local"
    columns = [
        TextColumn("[bold]batch"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[counts]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    ]
    start = time.perf_counter()
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("batch", total=len(jobs), counts="")

        def progress(c: dict) -> None:
            ran = c["done"] + c["failed"] + c["infeasible"]
            rate = 60 * ran / max(time.perf_counter() - start, 1e-9)
            bar.update(
                task,
                completed=c["skipped"] + ran,
                counts=f"failed {c['failed']}, running {c['running']}, {rate:.1f} jobs/min",
            )

        try:
            summary = run_batch(jobs, out, cfg, workers, ray, cpus_per_worker, progress)
        except KeyboardInterrupt:
            console.print(
                f"[yellow]interrupted[/yellow]: the finished jobs are in {out}/index.jsonl; "
                "the same command runs the rest"
            )
            raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print(
        f"{summary['jobs']} jobs: {summary['done']} done, {summary['infeasible']} infeasible, "
        f"{summary['failed']} failed, {summary['skipped']} skipped (finished before) in "
        f"{summary['seconds']:.0f} s ({summary['jobs_per_minute']:.1f} jobs/min); "
        f"wrote {out}/index.jsonl and {out}/results/"
    )
    if summary["failed"]:
        console.print(f"the failed jobs' errors are in their rows ({out}/index/JOB.json)")
    print(json.dumps(summary))
    raise typer.Exit(EXIT_INFEASIBLE if summary["failed"] else EXIT_OK)


@app.command()
def view(
    folder: Path = typer.Argument(..., help="A result folder of flexgrasp grasp / demo."),
    port: int = typer.Option(8080, help="Port on localhost."),
    export_html: Path | None = typer.Option(
        None, "--export-html", help="Write a one-file HTML viewer and exit."
    ),
) -> None:
    """Interactive 3D viewer in the browser (localhost only): the scene, the object and the
    samples in distinct colours; toggle samples, see each one's losses and metrics; drag to
    rotate, scroll to zoom, click to centre. Ctrl-C stops it."""
    from flexgrasp.viewer import export_html as write_html
    from flexgrasp.viewer import start_viewer

    if export_html is not None:
        console.print(f"wrote {write_html(folder, export_html)} (opens without a server)")
        return
    server = start_viewer(folder, port=port)
    console.print(f"viewer at http://127.0.0.1:{server.get_port()} (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        server.stop()


@app.command("export")
def export_cmd(
    folder: Path = typer.Argument(..., help="A result folder of flexgrasp grasp / demo."),
    format_: ExportFormat = typer.Option(ExportFormat.glb, "--format", help="File format."),
    out: Path | None = typer.Option(
        None, "--out", help="Output file (default: in FOLDER); with --rigged, a folder."
    ),
    rigged: bool = typer.Option(
        False,
        "--rigged",
        help="One rigged GLB per sample instead (skeleton, skin weights, the pose as joint "
        "rotations): sample_NN_rigged.glb.",
    ),
    sample: list[int] | None = typer.Option(
        None, "--sample", help="With --rigged: only these ranks (repeatable; default all)."
    ),
) -> None:
    """The scene, object and samples as one file for Blender and game engines (y-up GLB and
    OBJ, z-up PLY), or one rigged GLB per sample (--rigged)."""
    if rigged:
        from flexgrasp.viewer.rigged import export_rigged

        for path in export_rigged(folder, sample or None, out):
            console.print(f"wrote {path}")
        return
    from flexgrasp.viewer import export_meshes

    console.print(f"wrote {export_meshes(folder, format_.value, out)}")


@app.command()
def info(
    config: Path | None = typer.Option(None, help="YAML configuration file."),
    set_: list[str] = typer.Option([], "--set", help="Override, e.g. --set search.iters=300."),
) -> None:
    """Print the effective configuration (paper defaults plus overrides) as JSON, after
    checking it as a search would."""
    cfg = _load_config(config, set_)
    cfg.check()
    console.print_json(json.dumps(cfg.to_dict()))


train_app = typer.Typer(help="Rebuild the embedded priors from a seed.", no_args_is_help=True)
app.add_typer(train_app, name="train")


def _given(**options) -> dict:
    """The training options given on the command line (the rest keep the dataclass's
    defaults, which are the shipped priors' settings)."""
    return {k: v for k, v in options.items() if v is not None}


@train_app.command("pose-prior")
def train_pose_prior_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Output folder (the shipped files stay as they are)."
    ),
    seed: int = typer.Option(0, help="Random seed of the corpus and the training."),
    per_family: int = typer.Option(1200, help="Accepted poses per posture family."),
    vae_epochs: int = typer.Option(300, help="Epochs of the pose VAE."),
    pgp_epochs: int = typer.Option(600, help="Epochs of the pose-ground prior."),
    mocap: bool = typer.Option(True, help="Add the retargeted DeepMimic clips."),
    corpus: Path | None = typer.Option(None, help="Reuse a corpus file instead of building."),
    kl_weight: float | None = typer.Option(None, help="Weight of the VAE's KL term."),
    penetration_weight: float | None = typer.Option(
        None, help="VAE penalty on self-penetration (m^2) of decoded N(0, I) samples."
    ),
    balance_weight: float | None = typer.Option(
        None, help="VAE penalty on imbalance (m^2) of decoded N(0, I) samples."
    ),
    balance_margin: float | None = typer.Option(
        None, help="Centre of mass this far (m) inside the support polygon."
    ),
    sample_from_epoch: int | None = typer.Option(
        None, help="First VAE epoch with the sample penalties."
    ),
    augment_samples: int | None = typer.Option(
        None, help="VAE samples whose floors the pose-ground prior also learns (0: none)."
    ),
) -> None:
    """Build the anny pose corpus and train the pose VAE and the pose-ground prior (options
    left out keep the settings of the shipped priors)."""
    from flexgrasp.models.anny_model import AnnyBody
    from flexgrasp.train.pose_prior import PosePriorTraining, train_pose_prior

    cfg = PosePriorTraining(
        seed=seed,
        per_family=per_family,
        vae_epochs=vae_epochs,
        pgp_epochs=pgp_epochs,
        use_mocap=mocap,
        **_given(
            kl_weight=kl_weight,
            penetration_weight=penetration_weight,
            balance_weight=balance_weight,
            balance_margin_m=balance_margin,
            sample_from_epoch=sample_from_epoch,
            augment_samples=augment_samples,
        ),
    )
    paths = train_pose_prior(AnnyBody(), cfg, out, log=console.print, corpus_path=corpus)
    for name, path in paths.items():
        console.print(f"  {name}: {path}")


@train_app.command("pose-ground-shape")
def train_pose_ground_shape_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Output folder (the shipped files stay as they are)."
    ),
    seed: int = typer.Option(0, help="Random seed of the shapes, the samples and the fit."),
    shapes: int = typer.Option(96, min=1, help="Body shapes drawn over anny's sliders."),
    samples_per_shape: int = typer.Option(750, min=1, help="Prior samples stood per shape."),
    epochs: int = typer.Option(300, min=1, help="Epochs of the correction's fit."),
) -> None:
    """Train the pose-ground prior's correction for body shapes other than the mean adult, on
    the shipped pose VAE and pose-ground prior (README "Body shapes")."""
    from flexgrasp.data import POSE_GROUND_FILE, POSE_GROUND_SHAPE_FILE, POSE_PRIOR_FILE
    from flexgrasp.priors.pose_ground import PoseGroundMLP
    from flexgrasp.priors.vposer import PoseVAE
    from flexgrasp.train.pose_ground_shape import ShapeCorrectionTraining, train_shape_correction

    cfg = ShapeCorrectionTraining(
        seed=seed, shapes=shapes, samples_per_shape=samples_per_shape, epochs=epochs
    )
    vae, base = PoseVAE.from_file(POSE_PRIOR_FILE), PoseGroundMLP.from_file(POSE_GROUND_FILE)
    out.mkdir(parents=True, exist_ok=True)
    samples = out / "stood_samples.pt"  # not shipped: the training data, to fit again
    model = train_shape_correction(vae, base, cfg, log=console.print, samples_path=samples)
    path = out / POSE_GROUND_SHAPE_FILE.name
    model.to_file(path, **model.meta)
    console.print(f"  pose_ground_shape: {path}")


@train_app.command("grasp-prior")
def train_grasp_prior_cmd(
    out: Path = typer.Option(..., "--out", help="Output folder (the shipped file stays as it is)."),
    seed: int = typer.Option(0, help="Random seed of the synthesis and the training."),
    per_object: int = typer.Option(128, help="Grasps attempted per training object."),
    epochs_coarse: int | None = typer.Option(None, help="Epochs of CoarseNet."),
    epochs_refine: int | None = typer.Option(None, help="Epochs of RefineNet."),
    penetration_weight: float | None = typer.Option(
        None, help="RefineNet: weight of the hand-in-object depth (cm, summed over vertices)."
    ),
    contact_weight: float | None = typer.Option(
        None, help="RefineNet: weight of the training grasp's contacts kept on the surface."
    ),
    grasps: Path | None = typer.Option(None, help="Reuse a synthesized grasp set."),
) -> None:
    """Synthesize anny grasps on the GRAB training objects and train the grasp prior (options
    left out keep the settings of the shipped prior)."""
    from flexgrasp.models.anny_model import AnnyHand
    from flexgrasp.train.grasp_prior import (
        GraspNetTraining,
        GraspPriorTraining,
        train_grasp_prior,
    )

    path = train_grasp_prior(
        AnnyHand(),
        GraspPriorTraining(seed=seed, per_object=per_object),
        GraspNetTraining(
            seed=seed,
            **_given(
                epochs_coarse=epochs_coarse,
                epochs_refine=epochs_refine,
                penetration_weight=penetration_weight,
                contact_weight=contact_weight,
            ),
        ),
        out,
        log=console.print,
        grasps_path=grasps,
    )
    console.print(f"  grasp prior: {path}")


bench_app = typer.Typer(help="The scene benchmark (ReplicaGrasp format).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("build")
def bench_build_cmd(
    out: Path = typer.Option(..., "--out", help="Output folder."),
    seed: int = typer.Option(0, help="Random seed of placements and splits."),
    objects: str | None = typer.Option(
        None, help="Comma-separated object names (default: every one of --objects-from)."
    ),
    receptacles: str | None = typer.Option(None, help="Comma-separated receptacles (all)."),
    workers: int = typer.Option(2, min=1, help="Processes simulating in parallel."),
    furniture: Furniture = typer.Option(
        Furniture.boxes,
        help="boxes (29 receptacles built from boxes), sh3d (real furniture models of Debian's "
        "sweethome3d-furniture, supports found on their meshes), all, or none (rooms only).",
    ),
    object_set: ObjectSet = typer.Option(
        ObjectSet.grab,
        "--objects-from",
        help="grab (the 52 GRAB objects), sh3d (33 household objects of the furniture "
        "libraries the grasp prior never saw), all, or large (boxes and a basin of 25-50 cm "
        "for two-handed grasps: --hand both).",
    ),
    rooms: int = typer.Option(
        0,
        min=0,
        help="Whole rooms of 5-15 real furniture models to add (kitchen, living "
        "room, bedroom in turn).",
    ),
) -> None:
    """Drop every GRAB object on every receptacle with MuJoCo (upright and fallen), keep
    those at rest after 5 s, and write dset_info.npz, receptacles.npz and manifest.json.
    The last line printed is JSON: instances, placements_at_rest, furniture_models, objects,
    reserved_ids_used, seconds."""
    from rich.progress import Progress

    from flexgrasp.benchmark.build import build_benchmark, build_summary

    with Progress(console=console) as bar:
        task = bar.add_task(f"placing objects ({furniture.value})", total=None)
        manifest = build_benchmark(
            out,
            seed,
            objects.split(",") if objects else None,
            receptacles.split(",") if receptacles else None,
            workers,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
            furniture=furniture.value,
            rooms=rooms,
            object_set=object_set.value,
        )
    console.print(
        f"{manifest['kept']} of {manifest['attempted']} placements at rest "
        f"({manifest['val']} val, {manifest['test']} test) in {manifest['seconds']} s; "
        f"object heights {manifest['height_m']['min']:.2f}-"
        f"{manifest['height_m']['max']:.2f} m; wrote {out}"
    )
    print(json.dumps(build_summary(manifest)))


eval_app = typer.Typer(
    help="Measure a search over a benchmark split, or the embedded priors.", no_args_is_help=True
)
app.add_typer(eval_app, name="eval")


@eval_app.command("bench")
@with_search_options
def eval_bench_cmd(
    bench: Path = typer.Argument(..., help="ReplicaGrasp-format folder (flexgrasp bench build)."),
    out: Path = typer.Option(..., "--out", help="Output folder of this run."),
    split: Split = typer.Option(Split.val, help="Benchmark split."),
    limit: int | None = typer.Option(None, min=1, help="Only the first N instances of the split."),
    objects: Path | None = typer.Option(
        None,
        help="Folder of object meshes {name}.ply "
        "(real ReplicaGrasp; default: myosuite's GRAB meshes).",
    ),
    workers: int = typer.Option(1, "--workers", min=1, help="Workers (as flexgrasp batch's)."),
    ray: str | None = typer.Option(
        None, "--ray", help="local, auto or a cluster ADDRESS (as flexgrasp batch's)."
    ),
    cpus_per_worker: float = typer.Option(
        1.0, "--cpus-per-worker", min=0.01, help="CPUs (Ray resources, torch threads) per worker."
    ),
    opts: SearchOptions | None = None,
) -> None:
    """A search method over the instances of a benchmark split: per-instance rows (JSON
    lines), the aggregate (metrics.json), tables in the paper's layout (table.md, table.csv),
    plots against object height and the sigma sensitivity. Resumable: instances already done
    are skipped. --workers N runs N instances at once (on Ray)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from flexgrasp.evaluate.benchmark import run_benchmark_eval, run_label

    cfg = opts.to_config()
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[last]}"),
        TimeElapsedColumn(),
    ]
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(f"{run_label(cfg)} on {split.value}", total=None, last="")

        def progress(done, total, row):
            last = ""
            if row is not None:
                m = row.get("metrics", {})
                last = (
                    f"{row['key']}: {row['seconds']:.0f} s, contact "
                    f"{m.get('obj_contact_pct', 0):.2f} %, hands "
                    f"{m.get('hand_match_mm', float('nan')):.1f} mm"
                )
            bar.update(task, completed=done, total=total, last=last)

        try:
            metrics = run_benchmark_eval(
                bench,
                out,
                cfg,
                split.value,
                limit,
                objects,
                progress,
                workers=workers,
                ray="local" if ray is None and workers > 1 else ray,
                cpus_per_worker=cpus_per_worker,
            )
        except KeyboardInterrupt:
            done = len(list((out / "rows").glob("*.json")))
            console.print(
                f"[yellow]interrupted[/yellow]: {done} finished instances are kept in "
                f"{out}/rows; the same command goes on from there"
            )
            raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print_json(json.dumps({k: v for k, v in metrics.items() if k != "by_sigma_mm"}))
    console.print(
        f"wrote {out}/: rows.jsonl, metrics.json, table.md, table.csv, by_height.png, "
        "by_faces.png, sigma.png, posture.png, contact_sheet.png, random_sheet.png"
    )


@eval_app.command("pose-prior")
def eval_pose_prior_cmd(
    out: Path = typer.Option(Path("out/eval_pose_prior"), help="Output folder."),
    samples: int = typer.Option(1000, help="Samples drawn from N(0, I)."),
    seed: int = typer.Option(0, help="Random seed of the samples."),
    prior: Path | None = typer.Option(None, help="Pose prior file (default: shipped)."),
    pose_ground: Path | None = typer.Option(None, help="Pose-ground prior file."),
    shape_correction: Path | None = typer.Option(
        None, help="Its shape correction file (default: shipped; used off the mean adult)."
    ),
    corpus: Path | None = typer.Option(None, help="Corpus file (default: shipped)."),
    body: str | None = typer.Option(
        None, "--body", help="Measure at this body shape: age=6,height=1.15 (as grasp's)."
    ),
) -> None:
    """Plausibility of pose-prior samples: limits, self-penetration, balance, families."""
    from flexgrasp.evaluate.pose_prior import evaluate_pose_prior
    from flexgrasp.models import load_body_model
    from flexgrasp.priors.pose_ground import PoseGroundMLP, ShapeCorrectionMLP
    from flexgrasp.priors.vposer import PoseVAE

    cfg = Config()
    for key, value in parse_body_option(body).items():
        cfg.set(f"body.{key}", value, "--body")
    metrics = evaluate_pose_prior(
        load_body_model(cfg.models, cfg.body),
        out,
        prior=PoseVAE.from_file(prior) if prior else None,
        pgp=PoseGroundMLP.from_file(pose_ground) if pose_ground else None,
        corpus_path=corpus,
        samples=samples,
        seed=seed,
        correction=ShapeCorrectionMLP.from_file(shape_correction) if shape_correction else None,
    )
    console.print_json(json.dumps(metrics))
    console.print(f"wrote {out / 'metrics.json'} and {out / 'samples.png'}")


@eval_app.command("grasp-prior")
def eval_grasp_prior_cmd(
    out: Path = typer.Option(Path("out/eval_grasp_prior"), help="Output folder."),
    directions: int = typer.Option(32, help="Approach directions per held-out object."),
    seed: int = typer.Option(0, help="Random seed of rolls and latents."),
    prior: Path | None = typer.Option(None, help="Grasp prior file (default: shipped)."),
    hold: bool = typer.Option(True, help="Run the MuJoCo hold test."),
    hand: HandSide = typer.Option(
        HandSide.right,
        help="right (the prior), or left: its mirror image (reflect the "
        "object, decode, reflect back).",
    ),
) -> None:
    """Contact, penetration, thumb opposition, direction error, diversity and hold rate of
    the grasp prior on the held-out GRAB objects."""
    from flexgrasp.evaluate.grasp_prior import evaluate_grasp_prior
    from flexgrasp.models.anny_model import AnnyHand
    from flexgrasp.priors.grabnet import load_grasp_prior

    model = load_grasp_prior(prior or GRASP_PRIOR_FILE, AnnyHand())
    metrics = evaluate_grasp_prior(
        model, out, directions=directions, seed=seed, hold=hold, hand_side=hand.value
    )
    console.print_json(json.dumps({k: v for k, v in metrics.items() if k != "per_object"}))
    console.print(f"wrote {out / 'metrics.json'} and {out / 'grasps.png'}")


def _save_traceback() -> Path:
    """The current exception's traceback in a new file under the temporary folder."""
    fd, name = tempfile.mkstemp(prefix="flexgrasp-error-", suffix=".txt")
    with os.fdopen(fd, "w") as f:
        f.write(f"flexgrasp {__version__}\nargs: {sys.argv}\n\n{traceback.format_exc()}")
    return Path(name)


def main() -> None:
    debug = "--debug" in sys.argv[1:] or os.environ.get("FLEXGRASP_DEBUG") == "1"
    try:
        app()
    except FlexgraspError as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise SystemExit(EXIT_USAGE) from None
    except KeyboardInterrupt:
        console.print("[yellow]interrupted[/yellow] before there was anything to keep")
        raise SystemExit(EXIT_INTERRUPTED) from None
    except Exception as exc:  # noqa: BLE001 - a bug: one line and where its traceback went
        if debug:
            console.print(traceback.format_exc(), markup=False, highlight=False)
        saved = _save_traceback()
        line = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        console.print(
            f"[red]unexpected error[/red] ({line}); traceback saved to {saved} "
            "(run with --debug to print it; please report it with that file)",
            markup=True,
            highlight=False,
        )
        raise SystemExit(EXIT_UNEXPECTED) from None


if __name__ == "__main__":
    main()

"""One configuration object with the paper's defaults, overridable from YAML and the CLI.

Defaults follow the FLEX paper's supplement and the official code (``docs/method.md``,
"Hyperparameters"). Override from YAML (same nesting as the dataclasses) or with dotted
``key=value`` strings::

    cfg = Config.from_yaml("my.yaml").with_overrides(["search.iters=300", "models.backend=smplx"])

Values are checked as they are set (types, choices) and by :meth:`Config.check` (ranges and
combinations) before any model loads.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import reprlib
import typing
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import yaml

from flexgrasp.errors import ConfigError

# The mean adult (1.69 m, docs/method.md "The anny body model"); all 0.5 would give a
# 12-year-old.
MEAN_ADULT_PHENOTYPE = {
    "gender": 0.5,
    "age": 0.786,
    "muscle": 0.39,
    "weight": 0.38,
    "height": 0.37,
    "proportions": 0.5,
}


class Backend(StrEnum):
    """The human models: embedded anny, or SMPL-X + MANO from the user's files."""

    anny = "anny"
    smplx = "smplx"


class SearchMethod(StrEnum):
    """flex (the paper's method), ranking (best of random draws) or cmaes (CMA-ES)."""

    flex = "flex"
    ranking = "ranking"
    cmaes = "cmaes"


class Ablation(StrEnum):
    """The paper's ablations (Table 3): what a run leaves out."""

    none = "none"
    no_grasp_opt = "no_grasp_opt"  # alpha and w frozen at their start
    no_pose_opt = "no_pose_opt"  # v frozen at its start
    no_obstacle = "no_obstacle"  # obstacle weight 0
    no_pose_ground = "no_pose_ground"  # pitch and roll searched freely
    # the posture terms (not in the paper): each off alone, or all of them
    no_free_arm = "no_free_arm"  # the three free-arm terms
    no_free_arm_hang = "no_free_arm_hang"
    no_balance = "no_balance"
    no_flat_feet = "no_flat_feet"
    no_effort = "no_effort"
    no_crouch = "no_crouch"
    no_stance = "no_stance"
    no_posture = "no_posture"
    # the finishing steps after the search (not in the paper): the arm onto the grasp, the
    # fingers onto the object
    no_reach = "no_reach"
    no_contact = "no_contact"
    # the paper's FLEX exactly: no posture terms, no finishing steps
    paper = "paper"


class Hand(StrEnum):
    """The grasping hand: right (the paper's), left (the mirror image of a right-hand
    search, ``models/mirror.py``), auto (either, searched at once and ranked together) or
    both (a two-handed grasp: one body, a grasp for each hand)."""

    right = "right"
    left = "left"
    auto = "auto"
    both = "both"


class ReachSolver(StrEnum):
    """How the finishing's reach step moves the arm onto the grasp: ``adam`` (small steps of
    ``search.reach_lr``) or ``gauss_newton`` (damped Gauss-Newton steps on the same loss, its
    L1 terms reweighted, the Jacobian by finite differences; one-handed searches only, two
    hands keep Adam)."""

    adam = "adam"
    gauss_newton = "gauss_newton"


#: dotted key -> the choices it accepts
CHOICES: dict[str, type[StrEnum]] = {
    "models.backend": Backend,
    "search.method": SearchMethod,
    "search.ablation": Ablation,
    "search.hand": Hand,
    "search.reach_solver": ReachSolver,
}


@dataclass
class ModelsConfig:
    """Which human models to use and where the licensed files are."""

    backend: str = "anny"  # "anny" (embedded default) or "smplx" (SMPL-X + MANO, user files)
    phenotype: dict[str, float] = field(default_factory=lambda: dict(MEAN_ADULT_PHENOTYPE))
    # SMPL-X backend; each path falls back to an environment variable.
    smplx_path: str | None = None  # FLEXGRASP_SMPLX_PATH: SMPLX_NEUTRAL.npz or its folder
    mano_path: str | None = None  # FLEXGRASP_MANO_PATH: MANO_RIGHT.pkl or its folder
    mano_smplx_ids_path: str | None = None  # FLEXGRASP_MANO_SMPLX_IDS: MANO_SMPLX_vertex_ids.pkl
    smplx_gender: str = "neutral"
    subsample_vertices: int = 625  # subsampled body graph for the connectivity loss
    device: str = "cpu"

    def resolved_path(self, name: str) -> str | None:
        env = {
            "smplx_path": "FLEXGRASP_SMPLX_PATH",
            "mano_path": "FLEXGRASP_MANO_PATH",
            "mano_smplx_ids_path": "FLEXGRASP_MANO_SMPLX_IDS",
        }[name]
        return getattr(self, name) or os.environ.get(env)


@dataclass
class BodyConfig:
    """The body's shape in human units (anny only; each unset keeps ``models.phenotype``'s
    slider): mapped to anny's phenotype by ``flexgrasp.models.body_shape``."""

    age_years: float | None = None  # 1-90
    height_m: float | None = None  # metres, within what anny makes at that age
    weight_kg: float | None = None  # kilograms (anny's mesh volume x 980 kg/m^3)
    gender: float | None = None  # 0 male - 1 female, a mix in between
    # > 0: draw this many body shapes (anny's WHO-calibrated distribution, ages 5-80) and
    # share the kept samples and the latents among them (instead of the shape above)
    population: int = 0

    def is_set(self) -> bool:
        """Whether a shape (age, height, weight or gender) is given."""
        shape = (self.age_years, self.height_m, self.weight_kg, self.gender)
        return any(v is not None for v in shape)


@dataclass
class PriorsConfig:
    """Which priors to use: the embedded anny defaults (empty paths) or the released files.

    Each path falls back to an environment variable (FLEXGRASP_VPOSER_PATH, FLEXGRASP_PGP_PATH,
    FLEXGRASP_GRABNET_PATH). The released priors go with the SMPL-X + MANO backend.
    """

    vposer_path: str | None = None  # V02_05 folder (yaml + snapshots/*.ckpt) or a .ckpt
    pgp_path: str | None = None  # pgp.pth of the official FLEX code
    grabnet_path: str | None = None  # folder with coarsenet.pt, refinenet.pt, bps.npz

    def resolved_path(self, name: str) -> str | None:
        env = {
            "vposer_path": "FLEXGRASP_VPOSER_PATH",
            "pgp_path": "FLEXGRASP_PGP_PATH",
            "grabnet_path": "FLEXGRASP_GRABNET_PATH",
        }[name]
        return getattr(self, name) or os.environ.get(env)


@dataclass
class GeometryConfig:
    obstacle_margin_m: float = 0.005  # obstacles thickened by 5 mm (paper)
    sdf_voxel_m: float = 0.01  # voxel of the optimizer's signed-distance grid
    sdf_padding_m: float = 0.10  # grid extends this far beyond the obstacles
    sdf_max_voxels: int = 24_000_000  # the voxel grows (with a warning) past this count
    # the search reads exact distances where the grid is within this of the surface (0: the
    # grid alone), and within voxel / 2 - margin + 1 mm where the grid flattens, so that no
    # sheet of no thickness hides between samples (SDFGrid.refine_band_m); metrics: exact
    sdf_refine_m: float = 0.0025
    # free pockets the obstacles enclose (a closed cabinet of thin panels) count as solid in
    # the optimizer's grid (SDFGrid.fill_enclosed); the metrics keep the meshes as they are
    fill_enclosed: bool = True
    # obstacles standing on the floor are solid down into it in the optimizer's grid: their
    # bottom face is no way out for a foot stepped into a base (SDFGrid.solid_floor)
    solid_floor: bool = True


SEARCH_METHODS = tuple(m.value for m in SearchMethod)
ABLATIONS = tuple(a.value for a in Ablation)


@dataclass
class SearchConfig:
    """FLEX latent search (paper supplement + official flex.yaml; docs/method.md)."""

    method: str = "flex"  # flex | ranking (best of random draws) | cmaes (the cmaes package)
    # none | no_grasp_opt (alpha, w frozen at their start) | no_pose_opt (v frozen) |
    # no_obstacle (obstacle weight 0) | no_pose_ground (pitch and roll searched freely)
    ablation: str = "none"
    # the grasping hand: right | left | auto | both; None: the scene file's ``hand``, else right
    hand: str | None = None
    latents: int = 500  # N
    # FLEX draws this many times N starts and searches from the N with the lowest loss
    # before any step (1: the paper's N random starts; the fast preset: 16)
    start_pool: int = 1
    iters: int = 500
    keep: int = 16  # best samples returned
    prune_iters: list[int] = field(default_factory=lambda: [100, 150, 200, 250, 300])
    z_dim: int = 512
    hidden: int = 512  # the mapping MLP: z -> Linear -> ReLU -> Linear
    lr_z: float = 1e-3
    lr_mlp: float = 1e-4
    lr_drop_iter: int = 300
    lr_drop_factor: float = 5.0
    # output scalings of the mapping MLP
    scale_pose_latent: float = 5.0
    scale_transl: float = 10.0
    scale_angle: float = 20.0  # approach angle alpha, yaw (and pitch/roll without the prior)
    scale_grasp_latent: float = 0.0  # 0: w = 0, as in the paper's experiments
    # gradient scalings: t_xy / 3 (paper; the official code uses 0.3), v x 10
    grad_scale_transl: float = 1.0 / 3.0
    grad_scale_pose_latent: float = 10.0
    w_hand_match: float = 20.0
    w_obstacle: float = 1000.0
    w_gaze: float = 0.01
    # two-handed searches only (search.hand=both; not in the paper): the decoded grasps' own
    # hand vertices kept out of the obstacles, as the obstacle term keeps the body's (mean
    # |min(0, sd)|). The left grasp starts as the right's mirror image, not where there is
    # room, so a grasp inside a wall was common; the body's hand could then match it or keep
    # out of the wall, not both (0: off)
    w_grasp_obstacle: float = 1000.0
    # the same term in one-handed searches (off: the paper's). On the benchmark's 29
    # validation instances (fast preset) it traded hands for penetration: obstacle
    # 0.65 -> 0.42 %, object 1.80 -> 1.36 %, hands 8.8 -> 10.7 mm apart (docs/method.md)
    one_hand_grasp_obstacle: bool = False
    # two-handed searches only: spheres inside the body's head, trunk and legs
    # (models/inner_spheres.py: 121 on anny, radii 1.5-10 cm; not the arms) kept clear of
    # the obstacles, per metre of an obstacle's reach into a sphere, mean over spheres. A
    # 2 cm board through a head or a foot has the part's vertices on both of its faces,
    # whose pushes cancel; a sphere's centre sees it whole (0: off)
    w_obstacle_spheres: float = 1000.0
    # posture terms (not in the paper; docs/method.md "Posture terms"): per metre of free wrist
    # above its shoulder's drop, of centre of mass outside the support, of heel lift on tiptoe;
    # per N m of gravity torque
    w_free_arm: float = 1.0
    w_balance: float = 5.0
    w_flat_feet: float = 5.0
    w_effort: float = 0.0005
    # the free wrist costs above a point this many of its arm's lengths (shoulder to elbow to
    # wrist at rest) below its shoulder: 0.45 is 22 cm for the mean adult (the hand no higher
    # than ~27 deg below the horizontal). 0.3 (15 cm) left free arms held out sideways, which
    # a blind rater rejected; 0.6 leaned the demo's bodies back and cost contact
    free_arm_drop: float = 0.45
    # the free upper arm costs (per unit of sine) pointing out to the side beyond this angle
    # (degrees; REBA's "abducted" is 45): free arms held out sideways, below the shoulder,
    # were what raters rejected most after the crouches. At 30 deg the searched arms sat at
    # 25-30 deg, which a blind rater still called "held out"; anny's arm hanging by its
    # thigh is at about 0 deg (its wrist 23 deg from straight down)
    w_free_arm_out: float = 0.5
    free_arm_out_deg: float = 15.0
    # the free arm's shoulder -> wrist costs (per radian) beyond this angle from straight down
    # (degrees): hands held out in the air on a bent elbow, the upper arm hanging, were what
    # was left after the two terms above (posture.free_arm_lifted flags them past 45 deg)
    w_free_arm_hang: float = 0.3
    free_arm_hang_deg: float = 30.0
    # the feet's centres cost (per metre) further apart than this many of the body's hip
    # widths (its hip joints at rest: 2.0 is 45 cm for the mean adult); posture.wide_stance
    # flags 2.5: straddles and lunges were what the random sheets showed after the arm terms.
    # 0.5 left 17 % of the box set's humans in wide stances, 2 brought 23 % to 0.6 % on its
    # first 10 instances (the bottom drawers and compartments among them)
    w_stance: float = 2.0
    stance_hip_widths: float = 2.0
    # knee flexion (per radian, each knee) beyond what the object's height needs: 30 deg at
    # or above the stoop reach, 3 deg more per cm below (posture.free_knee_flexion_deg);
    # needless squats and lunges at table height were the raters' first complaint
    w_crouch: float = 0.25
    wrist_weight: float = 3.0
    # finishing (not in the paper; flexgrasp/search/finishing.py, docs/method.md
    # "Finishing"): after the search, Adam steps on the kept humans' right-arm joints bring
    # the hand onto the grasp (0 steps: none), then steps on their finger joints bring the
    # hand vertices within contact_band_m of the object to contact_gap_m of its surface,
    # pushing out any inside the object or the obstacles and the object's vertices out of the
    # hand (0 steps: fingers as decoded)
    # 30 steps (until session 15) left the worst hands 30-60 mm from their grasps in deep
    # compartments; 90 took a fridge bottom's 16 from 28 to 21 mm mean, for 0.5 s more
    reach_steps: int = 90
    # two-handed searches: the reach steps of both arms (0: none). The searched bodies' hands
    # ended 30-90 mm from one of their two grasps in compartments (the other on its grasp),
    # more than 90 steps of ~0.5 mm close; 250 took the six worst enclosed instances of the
    # large set from 63.6 to 93.8 % of humans with both hands within 10 mm, for 0.5-5 s more
    two_hand_reach_steps: int = 250
    # two-handed searches: the reach steps turn the neck and head out of the obstacles too
    # (the arms' joints alone otherwise). A head in the board above a low compartment was
    # most of what was left inside the furniture there
    two_hand_reach_head: bool = True
    reach_lr: float = 0.001  # radians per step (Adam): the hand moves ~0.5 mm a step
    # the reach step's solver (ReachSolver; reach_steps counts its steps): Adam, or damped
    # Gauss-Newton (one-handed searches)
    reach_solver: str = "adam"
    contact_steps: int = 30
    contact_lr: float = 0.02  # radians per step (Adam)
    contact_band_m: float = 0.025
    contact_gap_m: float = 0.0
    w_contact_penetration: float = 30.0  # per squared depth, against 1 per squared gap
    w_contact_prior: float = 1.0  # per squared radian of finger change (1e-4 m^2 units)
    w_contact_object_inside: float = 60.0  # per squared depth of object vertices in the hand
    hand_match_vertices: int = 256  # right-hand vertices matched in the search (0: all)
    # RefineNet passes in the last iterations and the result (None: the prior's own number,
    # anny 1, GrabNet 3)
    grasp_refine_iters: int | None = None
    grasp_refine_from_iter: int = 450  # before this, CoarseNet alone (4x cheaper)
    # two-handed searches read every body vertex (not the 937 of the subset) in their last
    # this many iterations (0: never): a head or a foot grazing a board in a compartment was
    # a patch of a few hundred vertices that fell between the subset's (61 on the head)
    two_hand_full_body_iters: int = 100
    # two-handed searches carry this many times search.keep past the last pruning, to the
    # end, and keep the best search.keep of them there (1: the paper's schedule). In a
    # compartment a candidate's head or foot often leaves the boards only in the full-body
    # iterations, after the paper's last pruning has chosen the 16
    two_hand_final_pool: int = 2
    # one-handed searches: the same (1: the paper's schedule; the fast preset: 2)
    one_hand_final_pool: int = 1
    # start: pelvis at U(min, min + radius) from the object, on free floor, facing it +- spread
    init_transl_radius_m: float = 0.5
    init_min_distance_m: float = 0.25
    init_yaw_spread_rad: float = 1.5707963
    # two-handed searches start where the object is in clear reach (a free straight line from
    # it at its height) and face it within this spread: both arms go in at its sides. In a
    # fridge 7 % of the one-hand starts were clear and faced the object within 30 degrees
    two_hand_clear_reach: bool = True
    two_hand_yaw_spread_rad: float = 0.7853982
    init_head_gain: float = 0.02  # initial size of the MLP's translation and yaw outputs
    ranking_draws: int = 8000  # ranking: random candidates drawn and ranked
    cmaes_population: int = 32  # cmaes: one run per kept sample, this many per generation
    cmaes_generations: int = 150
    max_hand_residual_mm: float = 20.0  # a sample whose hands are further apart is infeasible
    # processes sharing each search step's candidates: this one and forks of it (Linux, CPU),
    # one per torch thread, each on one thread, where this process has 2 to this many
    # threads (with more it steps alone on all of them); the same result whatever the count
    # (search/split.py). 1: this process alone
    step_processes: int = 2
    # the fewest candidates a process takes in a split step: smaller batches are stepped by
    # this process alone (at 32 candidates a step's fixed cost, ~25 ms on one core, is most
    # of it, and two processes of 16 gain nothing)
    split_min_candidates: int = 32
    seed: int = 0


@dataclass
class EvalConfig:
    # Threshold on *squared* distance (m^2), as kaolin's point_to_mesh_distance returns:
    # 1e-6 m^2 = 1 mm. See docs/method.md, "Metrics".
    sigma: float = 1e-6


#: the largest YAML file read (a scene or a configuration is a few kB)
MAX_YAML_BYTES = 16 * 2**20


def parse_yaml_text(text: str, error: type[Exception], where: str) -> Any:
    """``yaml.safe_load`` whose every failure is an ``error`` naming ``where``: invalid
    YAML, tags that would build Python objects, nesting deep enough to exhaust the stack."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{where}: not valid YAML ({' '.join(str(exc).split())})") from None
    except RecursionError:
        raise error(f"{where}: nested too deeply to be a scene or a configuration") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise error(f"{where}: not a usable value ({str(exc).split(';')[0]})") from None


def read_yaml_file(path: str | Path, error: type[Exception], what: str) -> Any:
    """The YAML in ``path`` (UTF-8, at most :data:`MAX_YAML_BYTES`), or an ``error`` saying
    what is wrong with the file: missing, a folder, unreadable, too long a name, not UTF-8,
    not YAML."""
    path = Path(path)
    try:
        if not path.exists():
            raise error(f"{what} not found: {path}")
        if not path.is_file():
            raise error(f"{path}: is not a file (a {what} is a YAML file)")
        if path.stat().st_size > MAX_YAML_BYTES:
            raise error(f"{path}: {path.stat().st_size} bytes is too large for a {what}")
        raw = path.read_bytes()
    except OSError as exc:  # a name too long, no permission, ...
        raise error(f"{what} {str(path)[:80]!r} cannot be read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}); save it as UTF-8") from None
    return parse_yaml_text(text, error, str(path))


class Gender(StrEnum):
    """The SMPL-X model files: SMPLX_NEUTRAL.npz, SMPLX_MALE.npz, SMPLX_FEMALE.npz."""

    neutral = "neutral"
    male = "male"
    female = "female"


CHOICES["models.smplx_gender"] = Gender
SECTIONS: dict[str, type] = {
    "models": ModelsConfig,
    "body": BodyConfig,
    "priors": PriorsConfig,
    "geometry": GeometryConfig,
    "search": SearchConfig,
    "eval": EvalConfig,
}


@dataclass(frozen=True)
class Bounds:
    """The closed range ``[low, high]`` a number must lie in (``low`` excluded when
    ``open_low``: a voxel or a divisor of 0 is no size)."""

    low: float
    high: float
    open_low: bool = False

    def __contains__(self, x: float) -> bool:
        return (self.low < x if self.open_low else self.low <= x) and x <= self.high

    def __str__(self) -> str:
        def show(x: float) -> str:
            return str(int(x)) if float(x).is_integer() else f"{x:g}"

        return f"{'(' if self.open_low else '['}{show(self.low)}, {show(self.high)}]"


_COUNT, _ITER, _WEIGHT, _SCALE = Bounds(1, 1e5), Bounds(0, 1e5), Bounds(0, 1e9), Bounds(0, 1e3)
#: dotted key -> the range of every number in it (a list's items, a mapping's values); a
#: test checks that each numeric setting has one
BOUNDS: dict[str, Bounds] = {
    "models.phenotype": Bounds(0, 1),
    "models.subsample_vertices": Bounds(16, 1e5),
    "body.age_years": Bounds(1, 90),
    "body.height_m": Bounds(0.5, 2.5),
    "body.weight_kg": Bounds(5, 250),
    "body.gender": Bounds(0, 1),
    "body.population": Bounds(0, 1000),
    "geometry.obstacle_margin_m": Bounds(0, 0.1),
    "geometry.sdf_voxel_m": Bounds(0.0005, 0.2),
    "geometry.sdf_padding_m": Bounds(0, 2),
    "geometry.sdf_max_voxels": Bounds(1e3, 1e9),  # 1e9 float32 voxels: 4 GB
    "geometry.sdf_refine_m": Bounds(0, 0.5),
    "search.latents": _COUNT,
    "search.iters": _ITER,
    "search.keep": Bounds(1, 1e4),
    "search.prune_iters": _ITER,
    "search.z_dim": Bounds(1, 4096),
    "search.hidden": Bounds(1, 8192),
    "search.lr_z": Bounds(0, 10),
    "search.lr_mlp": Bounds(0, 10),
    "search.lr_drop_iter": _ITER,
    "search.lr_drop_factor": Bounds(0, 1e6, open_low=True),
    "search.scale_pose_latent": _SCALE,
    "search.scale_transl": _SCALE,
    "search.scale_angle": _SCALE,
    "search.scale_grasp_latent": _SCALE,
    "search.grad_scale_transl": _SCALE,
    "search.grad_scale_pose_latent": _SCALE,
    "search.w_hand_match": _WEIGHT,
    "search.w_obstacle": _WEIGHT,
    "search.w_gaze": _WEIGHT,
    "search.w_grasp_obstacle": _WEIGHT,
    "search.w_obstacle_spheres": _WEIGHT,
    "search.w_free_arm": _WEIGHT,
    "search.w_balance": _WEIGHT,
    "search.w_flat_feet": _WEIGHT,
    "search.w_effort": _WEIGHT,
    "search.w_free_arm_out": _WEIGHT,
    "search.w_crouch": _WEIGHT,
    "search.free_arm_out_deg": Bounds(0, 90),
    "search.w_free_arm_hang": _WEIGHT,
    "search.free_arm_hang_deg": Bounds(0, 180),
    "search.w_stance": _WEIGHT,
    "search.stance_hip_widths": Bounds(0, 20),
    "search.free_arm_drop": Bounds(0, 1),
    "search.wrist_weight": _SCALE,
    "search.reach_steps": Bounds(0, 1e4),
    "search.reach_lr": Bounds(0, 1),
    "search.contact_steps": Bounds(0, 1e4),
    "search.contact_lr": Bounds(0, 1),
    "search.contact_band_m": Bounds(0, 0.1),
    "search.contact_gap_m": Bounds(0, 0.01),
    "search.w_contact_penetration": _WEIGHT,
    "search.w_contact_prior": _WEIGHT,
    "search.w_contact_object_inside": _WEIGHT,
    "search.hand_match_vertices": Bounds(0, 1e5),
    "search.grasp_refine_iters": Bounds(0, 20),
    "search.grasp_refine_from_iter": _ITER,
    "search.two_hand_full_body_iters": _ITER,
    "search.two_hand_final_pool": Bounds(1, 16),
    "search.one_hand_final_pool": Bounds(1, 16),
    "search.start_pool": Bounds(1, 64),
    "search.step_processes": Bounds(1, 64),
    "search.split_min_candidates": Bounds(1, 1e5),
    "search.two_hand_reach_steps": Bounds(0, 1e4),
    "search.init_transl_radius_m": Bounds(0, 5, open_low=True),
    "search.init_min_distance_m": Bounds(0, 5),
    "search.init_yaw_spread_rad": Bounds(0, 6.2832),
    "search.two_hand_yaw_spread_rad": Bounds(0, 6.2832),
    "search.init_head_gain": Bounds(0, 10),
    "search.ranking_draws": Bounds(1, 1e7),
    "search.cmaes_population": Bounds(2, 1e4),  # CMA-ES needs two to estimate a spread
    "search.cmaes_generations": Bounds(1, 1e5),
    "search.max_hand_residual_mm": Bounds(0, 1000, open_low=True),
    "search.seed": Bounds(0, 2**32 - 1),
    "eval.sigma": Bounds(0, 0.01, open_low=True),  # m^2: up to 10 cm
}
_DEVICE = re.compile(r"cpu|cuda(:\d{1,2})?|mps")


def _closest(name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


_SHORT_REPR = reprlib.Repr()
_SHORT_REPR.maxlevel, _SHORT_REPR.maxlist, _SHORT_REPR.maxdict = 3, 6, 6
_SHORT_REPR.maxstring, _SHORT_REPR.maxother, _SHORT_REPR.maxlong = 60, 60, 40


def short_repr(value: Any) -> str:
    """A value as the user wrote it, cut short (nested aliases can hold billions of items)."""
    text = _SHORT_REPR.repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _number(dotted: str, value: Any, kind: type, source: str) -> int | float:
    """``value`` as an int or float of :data:`BOUNDS`'s range, or a :class:`ConfigError`.

    Integers may come as ``300.0``, floats as text (YAML 1.1 reads ``4e-6`` as a string)."""
    what = "an integer" if kind is int else "a number"
    bad = ConfigError(
        f"{source}: '{dotted}' must be {what} in {BOUNDS[dotted]}, got {short_repr(value)}"
    )
    if isinstance(value, bool):
        raise bad
    if isinstance(value, str) and kind is float:
        try:
            value = float(value)
        except ValueError:
            raise bad from None
    if not isinstance(value, (int, float)):
        raise bad
    try:
        number = float(value)
    except OverflowError:  # a 400-digit integer
        raise bad from None
    if not math.isfinite(number) or number not in BOUNDS[dotted]:
        raise bad
    if kind is int:
        if not number.is_integer():
            raise bad
        return int(value)
    return number


def checked_value(dotted: str, value: Any, source: str = "option") -> Any:
    """``value`` for setting ``dotted`` converted to the setting's type, or a
    :class:`ConfigError` saying what the setting takes: the type (integers where counts),
    the range (:data:`BOUNDS`), the choices (:data:`CHOICES`)."""
    section, key = dotted.split(".")
    hint = typing.get_type_hints(SECTIONS[section])[key]
    args = typing.get_args(hint)
    optional = type(None) in args
    if optional:
        (hint,) = [a for a in args if a is not type(None)]
    if value is None:
        if optional:
            return None
        raise ConfigError(f"{source}: '{dotted}' needs a value")
    if dotted in CHOICES:
        choices = CHOICES[dotted]
        try:
            return choices(value).value
        except ValueError:
            raise ConfigError(
                f"{source}: '{dotted}' must be one of {[c.value for c in choices]}, "
                f"got {short_repr(value)}"
            ) from None
    origin = typing.get_origin(hint)
    if origin is list:
        if not isinstance(value, (list, tuple)) or len(value) > 1000:
            raise ConfigError(
                f"{source}: '{dotted}' must be a list of integers, got {short_repr(value)}"
            )
        return [_number(dotted, v, int, source) for v in value]
    if origin is dict:
        known = list(MEAN_ADULT_PHENOTYPE)
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: '{dotted}' must be a mapping, e.g. {{height: 0.5}}")
        for k in value:
            if k not in known:
                raise ConfigError(
                    f"{source}: unknown key '{k}' in '{dotted}'{_closest(k, known)}; known: {known}"
                )
        return {k: _number(dotted, v, float, source) for k, v in value.items()}
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(
                f"{source}: '{dotted}' must be true or false, got {short_repr(value)}"
            )
        return value
    if hint in (int, float):
        return _number(dotted, value, hint, source)
    if hint is str:
        if dotted == "models.device" and not (isinstance(value, str) and _DEVICE.fullmatch(value)):
            raise ConfigError(
                f"{source}: 'models.device' must be cpu, cuda or cuda:N, got {short_repr(value)}"
            )
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{dotted}' must be text, got {short_repr(value)}")
        if len(value) > 4096:
            raise ConfigError(f"{source}: '{dotted}' is {len(value)} characters long")
        return value
    raise AssertionError(f"no check for {dotted} of type {hint}")  # a new kind of setting


class Preset(StrEnum):
    """Named bundles of settings: ``paper`` (the defaults) or ``fast``."""

    paper = "paper"
    fast = "fast"


#: preset -> the settings it changes (README "Speed"). ``fast``: a quarter of the candidates
#: and half the iterations on the same schedule shape (the learning-rate drop and RefineNet's
#: passes at the same share of the run), 1.5x the learning rates, and 1.5 cm obstacle voxels
#: (the band of exact samples costs the square of 1 / voxel). Chosen on the demo and the
#: bench's furniture scene from 8 settings (bench/search.py). On the benchmark's 29
#: validation instances (session 24, README "Benchmarks"): the search starts from the best
#: 128 of 2,048 draws by their loss before any step (search.start_pool = 16: obstacle
#: penetration 0.62 -> 0.40 %, object penetration 1.66 -> 1.14 %, plausible 66 -> 87 %,
#: hands 7.3 -> 4.0 mm apart: the paper's settings' 0.40 %, 1.29 %, 86 %, 4.3 mm), and
#: the halving stops at 32, the best 16 kept after the last iteration (a pool of 2: hands
#: 8.8 -> 7.3 mm, the rest within noise). Session 25, seeds 0-2: 150 reach steps (~0.4 s) took
#: the hands from 4.3 to 3.8 mm apart (the paper's settings: 3.8 mm), the rest unchanged.
#: Session 26, seeds 0-2: the reach by 30 Gauss-Newton steps (~0.3 s against ~0.7 s for 150
#: of Adam's): hands 3.8 -> 3.4 mm apart, the rest as it was. 200 or 225 iterations (50 or 25
#: fewer after the learning-rate drop) saved ~1 or ~0.5 s more but left 2 points fewer
#: plausible humans (77.7 and 78.0 against 79.7 %: the free hand held up, wide stances).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "fast": {
        "search.latents": 128,
        "search.start_pool": 16,
        "search.iters": 250,
        "search.prune_iters": [62, 112, 150],
        "search.lr_drop_iter": 150,
        "search.grasp_refine_from_iter": 212,
        "search.lr_z": 1.5e-3,
        "search.lr_mlp": 1.5e-4,
        "search.one_hand_final_pool": 2,
        "search.reach_solver": "gauss_newton",
        "search.reach_steps": 30,
        "geometry.sdf_voxel_m": 0.015,
    },
}


@dataclass
class Config:
    models: ModelsConfig = field(default_factory=ModelsConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    priors: PriorsConfig = field(default_factory=PriorsConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_flat_dict(self) -> dict[str, Any]:
        """``{"search.iters": 500, ...}``: one dotted key per setting (the phenotype dict is one
        value), for comparing two configurations key by key."""
        return {
            f"{section}.{key}": value
            for section, values in self.to_dict().items()
            for key, value in values.items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> Config:
        cfg = cls()
        for section, values in (data or {}).items():
            if section not in SECTIONS:
                raise ConfigError(
                    f"{source}: unknown section '{section}'{_closest(section, list(SECTIONS))}; "
                    f"expected one of {list(SECTIONS)}"
                )
            if not isinstance(values, dict):
                raise ConfigError(f"{source}: section '{section}' must be a mapping")
            for key, value in values.items():
                cfg._set(f"{section}.{key}", value, source)
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path) -> Config:
        data = read_yaml_file(path, ConfigError, "config file") or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: the top level must be a mapping of sections")
        return cls.from_dict(data, source=str(path))

    def with_overrides(self, overrides: list[str] | None) -> Config:
        """A copy with dotted ``section.key=value`` overrides (values parsed as YAML)."""
        cfg = dataclasses.replace(
            self,
            **{
                f.name: dataclasses.replace(getattr(self, f.name)) for f in dataclasses.fields(self)
            },
        )
        for item in overrides or []:
            if "=" not in item:
                raise ConfigError(f"override '{item}' must look like section.key=value")
            key, raw = item.split("=", 1)
            cfg._set(
                key.strip(), parse_yaml_text(raw, ConfigError, f"override '{item}'"), "override"
            )
        return cfg

    def with_preset(self, name: str) -> Config:
        """A copy with the settings of preset ``name`` (:data:`PRESETS`)."""
        try:
            values = PRESETS[Preset(name).value]
        except ValueError:
            raise ConfigError(f"unknown preset '{name}'; use one of {list(PRESETS)}") from None
        cfg = self.with_overrides([])
        for key, value in values.items():
            cfg._set(key, value, f"preset {name}")
        return cfg

    def set(self, dotted: str, value: Any, source: str = "option") -> None:
        """Set ``section.key`` in place, checked like a YAML value."""
        self._set(dotted, value, source)

    def check(self) -> None:
        """Raise :class:`ConfigError` for values no search can run with (before any model
        loads: a wrong setting costs no waiting). Every value is checked again (one may have
        been set behind the configuration's back), then their combinations."""
        for section, cls in SECTIONS.items():
            for f in dataclasses.fields(cls):
                dotted = f"{section}.{f.name}"
                value = getattr(getattr(self, section), f.name)
                checked_value(dotted, value, "configuration")
        s = self.search
        if s.keep > s.latents and s.method == SearchMethod.flex:
            raise ConfigError(f"search.keep ({s.keep}) cannot exceed search.latents ({s.latents})")
        if s.keep > s.ranking_draws and s.method == SearchMethod.ranking:
            raise ConfigError(
                f"search.keep ({s.keep}) cannot exceed search.ranking_draws ({s.ranking_draws})"
            )
        if self.body.population and self.body.is_set():
            raise ConfigError(
                "body.population draws the shapes; leave age, height, weight and gender unset"
            )
        if self.body.population > s.keep:
            raise ConfigError(
                f"body.population ({self.body.population}) cannot exceed search.keep "
                f"({s.keep}): each shape keeps at least one sample"
            )
        if (self.body.is_set() or self.body.population) and self.models.backend != "anny":
            raise ConfigError(
                "body (age, height, weight, gender) shapes the anny body; SMPL-X's shape is its "
                f"betas (models.backend is '{self.models.backend}')"
            )
        dev = self.models.device
        if dev.startswith("cuda"):
            import torch  # only here: the configuration itself needs no torch

            if not torch.cuda.is_available():
                raise ConfigError(
                    f"models.device is '{dev}' but torch sees no CUDA device; use cpu"
                )

    def _set(self, dotted: str, value: Any, source: str) -> None:
        parts = dotted.split(".")
        if len(parts) != 2:
            raise ConfigError(f"{source}: '{dotted}' must be section.key")
        section, key = parts
        obj = getattr(self, section, None)
        if obj is None or not dataclasses.is_dataclass(obj):
            close = _closest(section, [f.name for f in dataclasses.fields(self)])
            raise ConfigError(f"{source}: unknown section '{section}'{close}")
        names = [f.name for f in dataclasses.fields(obj)]
        if key not in names:
            close = _closest(key, names)
            raise ConfigError(
                f"{source}: unknown key '{section}.{key}'{close}; known keys: {sorted(names)}"
            )
        setattr(obj, key, checked_value(dotted, value, source))

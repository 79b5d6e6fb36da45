"""`flexgrasp train pose-ground-shape`: the pose-ground prior's correction for anny body shapes
other than the mean adult, reproducibly from one seed.

The shipped pose-ground prior learned the floors of the mean adult's poses. anny's sliders
change the proportions (a 1.95 m adult's legs and trunk are not the mean adult's scaled), and
at the mean adult's pitch and roll a third of a tall adult's prior samples fell over. For each
of ``shapes`` bodies drawn over anny's sliders, ``samples_per_shape`` samples of the pose prior
are stood on the floor as the corpus stands its mocap poses (ankle-strategy tip, then the
stable resting plane with the centre of mass inside the support:
:func:`~flexgrasp.train.pose_corpus.stand_on_legs`), and a small MLP learns what to add to the
prior's (pitch, roll, height) at that shape (:class:`~flexgrasp.priors.pose_ground.
ShapeCorrectionMLP`, zero at the mean adult by construction, so the mean adult's searches do
not change).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch

from flexgrasp.config import MEAN_ADULT_PHENOTYPE
from flexgrasp.models.anny_model import AnnyBody
from flexgrasp.models.body_shape import age_slider
from flexgrasp.models.pose_checks import PoseChecks
from flexgrasp.priors.pose_ground import SHAPE_KEYS, PoseGroundMLP, ShapeCorrectionMLP, sliders_of
from flexgrasp.priors.vposer import PoseVAE
from flexgrasp.train.pose_corpus import stand_on_legs
from flexgrasp.train.pose_prior import fit_huber


@dataclass
class ShapeCorrectionTraining:
    """Settings of ``flexgrasp train pose-ground-shape`` (the shipped file uses the defaults)."""

    seed: int = 0
    shapes: int = 96
    samples_per_shape: int = 750
    ages_years: tuple[float, float] = (5.0, 80.0)  # drawn uniformly; the other sliders U(0, 1)
    # the centre of mass this far inside the support (as the prior's own round 2); 2 cm left
    # out more of the samples the search visits: 1.95 m adult balanced 87-89 % against 89-90 %
    margin_m: float = 0.01
    hidden: int = 512  # 256 on 64 shapes: the same shares within 0.3 points
    epochs: int = 300
    lr: float = 3e-3


def training_shapes(count: int, seed: int, ages_years=(5.0, 80.0)) -> list[dict[str, float]]:
    """``count`` anny phenotypes: the age uniform in years, every other slider of
    :data:`SHAPE_KEYS` uniform over 0-1 (the corners of the slider box included in the
    spread: a correction must hold for any body a user asks for, not only likely ones)."""
    gen = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(count):
        u = torch.rand(len(SHAPE_KEYS), generator=gen).tolist()
        p = dict(zip(SHAPE_KEYS, u, strict=True))
        p["age"] = age_slider(ages_years[0] + u[1] * (ages_years[1] - ages_years[0]))
        out.append({**MEAN_ADULT_PHENOTYPE, **p})
    return out


def stood_samples(
    vae: PoseVAE, shapes: list[dict[str, float]], cfg: ShapeCorrectionTraining, log=print
) -> dict[str, torch.Tensor]:
    """Prior samples stood on the floor at each shape: pose (N, J, 3), sliders (N, S),
    pitch, roll (N,) radians, height (N,) m (the samples that stand; the rest are left out)."""
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    parts = {k: [] for k in ("pose", "sliders", "pitch", "roll", "height")}
    for k, phenotype in enumerate(shapes):
        t0 = time.perf_counter()
        checks = PoseChecks.for_anny(AnnyBody(phenotype))
        with torch.no_grad():
            pose = vae.decode(torch.randn(cfg.samples_per_shape, vae.latent_dim, generator=gen))
        acc = stand_on_legs(checks, pose, cfg.margin_m)
        parts["pose"].append(acc.pose.float())
        parts["sliders"].append(sliders_of(phenotype).expand(len(acc.pose), -1))
        for key in ("pitch", "roll", "height"):
            parts[key].append(getattr(acc, key).float())
        log(
            f"  shape {k + 1}/{len(shapes)}: {len(acc.pose)} of {len(pose)} stand"
            f" ({time.perf_counter() - t0:.1f} s)"
        )
    return {k: torch.cat(v) for k, v in parts.items()}


def fit_correction(
    base: PoseGroundMLP, data: dict[str, torch.Tensor], cfg: ShapeCorrectionTraining, log=print
) -> ShapeCorrectionMLP:
    """The correction that brings ``base``'s (pitch, roll, height) to the stood samples' own,
    by a Huber loss (radians, metres) as the prior's own training."""
    torch.manual_seed(cfg.seed)
    model = ShapeCorrectionMLP(base.num_joints, MEAN_ADULT_PHENOTYPE, cfg.hidden)
    with torch.no_grad():
        g = base(data["pose"])
        residual = torch.stack(
            [data["pitch"] - g.pitch, data["roll"] - g.roll, data["height"] - g.height], -1
        )

    def predict(idx: torch.Tensor) -> torch.Tensor:
        return model(data["pose"][idx], data["sliders"][idx])

    fit_huber(model, predict, residual, cfg.epochs, cfg.lr, cfg.seed + 2, log, "correction", 50)
    return model.eval().requires_grad_(False)


def train_shape_correction(
    vae: PoseVAE,
    base: PoseGroundMLP,
    cfg: ShapeCorrectionTraining,
    log=print,
    samples_path: Path | None = None,
) -> ShapeCorrectionMLP:
    """Draw the shapes, stand the prior's samples at each (saved to ``samples_path`` when
    given), fit the correction."""
    shapes = training_shapes(cfg.shapes, cfg.seed, cfg.ages_years)
    log(f"standing {cfg.samples_per_shape} prior samples at each of {len(shapes)} body shapes")
    data = stood_samples(vae, shapes, cfg, log)
    if samples_path is not None:  # to fit again without standing them again
        torch.save(data, samples_path)
    log(f"fitting the correction on {len(data['pose'])} stood samples")
    model = fit_correction(base, data, cfg, log)
    model.meta = {"seed": cfg.seed, "settings": vars(cfg), "stood": len(data["pose"])}
    return model


__all__ = [
    "ShapeCorrectionTraining",
    "fit_correction",
    "stood_samples",
    "train_shape_correction",
    "training_shapes",
]

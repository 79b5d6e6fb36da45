"""Frozen generative priors behind the PosePrior / PoseGroundPrior / GraspPrior interfaces."""

from __future__ import annotations

import torch

from flexgrasp.config import MEAN_ADULT_PHENOTYPE, Config
from flexgrasp.data import (
    GRASP_PRIOR_FILE,
    POSE_GROUND_FILE,
    POSE_GROUND_SHAPE_FILE,
    POSE_PRIOR_FILE,
)
from flexgrasp.errors import ConfigError
from flexgrasp.models import BodyModel
from flexgrasp.priors.base import (
    Grasp,
    GraspPrior,
    GroundPose,
    PoseGroundPrior,
    PosePrior,
    ground_orientation,
    pitch_roll_from_up,
)
from flexgrasp.priors.grabnet import load_grabnet, load_grasp_prior
from flexgrasp.priors.pose_ground import (
    PoseGroundMLP,
    ShapeCorrectionMLP,
    ShapedPoseGround,
    sliders_of,
)
from flexgrasp.priors.vposer import PoseVAE, load_vposer

_RELEASED = ("vposer_path", "pgp_path", "grabnet_path")


def anny_pose_ground(
    phenotype: dict[str, float] | None,
    base: PoseGroundMLP | None = None,
    correction: ShapeCorrectionMLP | None = None,
) -> PoseGroundPrior:
    """The pose-ground prior of an anny body with these sliders: ``base`` (default: the shipped
    mean-adult prior) as it is at the correction's reference shape (the mean adult), else
    wrapped with the shape correction (default: the shipped one)."""
    base = base or PoseGroundMLP.from_file(POSE_GROUND_FILE)
    if phenotype is None:
        return base
    if correction is None:
        if torch.equal(sliders_of(phenotype), sliders_of(MEAN_ADULT_PHENOTYPE)):
            return base  # the shipped correction's reference: no need to read it
        correction = ShapeCorrectionMLP.from_file(POSE_GROUND_SHAPE_FILE)
    if torch.equal(sliders_of(phenotype), correction.reference):
        return base
    return ShapedPoseGround(base, correction, phenotype)


def load_priors(cfg: Config, body: BodyModel) -> tuple[PosePrior, PoseGroundPrior, GraspPrior]:
    """The pose, pose-ground and grasp priors for ``body`` that the configuration names:
    the shipped anny weights by default, the released VPoser / pgp / GrabNet files when their
    paths are set (they need the SMPL-X + MANO backend)."""
    p, backend = cfg.priors, cfg.models.backend
    hand = body.make_hand_model()
    if backend == "anny":
        for name in _RELEASED:
            if getattr(p, name):
                raise ConfigError(
                    f"priors.{name} is set, but the released priors are for SMPL-X + MANO; "
                    "set models.backend=smplx or clear it"
                )
        return (
            PoseVAE.from_file(POSE_PRIOR_FILE),
            anny_pose_ground(getattr(body, "phenotype", None)),
            load_grasp_prior(GRASP_PRIOR_FILE, hand),
        )
    missing = [n for n in _RELEASED if not p.resolved_path(n)]
    if missing:
        raise ConfigError(
            f"the smplx backend needs the released priors; set priors.{', priors.'.join(missing)}"
            " (or FLEXGRASP_VPOSER_PATH / FLEXGRASP_PGP_PATH / FLEXGRASP_GRABNET_PATH)"
        )
    return (
        load_vposer(p.resolved_path("vposer_path")),
        PoseGroundMLP.from_file(p.resolved_path("pgp_path")),
        load_grabnet(p.resolved_path("grabnet_path"), hand),
    )


__all__ = [
    "anny_pose_ground",
    "ShapeCorrectionMLP",
    "ShapedPoseGround",
    "Grasp",
    "GraspPrior",
    "GroundPose",
    "PoseGroundMLP",
    "PoseGroundPrior",
    "PosePrior",
    "PoseVAE",
    "ground_orientation",
    "load_grabnet",
    "load_grasp_prior",
    "load_priors",
    "load_vposer",
    "pitch_roll_from_up",
]

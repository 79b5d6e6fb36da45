"""Differentiable humans behind the BodyModel / HandModel interfaces."""

from __future__ import annotations

from flexgrasp.config import BodyConfig, ModelsConfig
from flexgrasp.errors import ConfigError
from flexgrasp.models.anny_model import AnnyBody, AnnyHand
from flexgrasp.models.base import (
    BodyModel,
    BodyVertexSets,
    HandModel,
    ModelOutput,
    Rig,
    SubsampledMesh,
)
from flexgrasp.models.body_shape import anny_phenotype
from flexgrasp.models.joint_limits import JointLimits
from flexgrasp.models.smplx_model import ManoHand, SmplxBody


def load_body_model(cfg: ModelsConfig | None = None, shape: BodyConfig | None = None) -> BodyModel:
    """The body model the configuration names (its paired hand: ``.make_hand_model()``), of
    the ``shape`` given in human units (anny; unset: ``cfg.phenotype``'s sliders)."""
    cfg = cfg or ModelsConfig()
    shaped = shape is not None and shape.is_set()
    if shaped and cfg.backend != "anny":
        raise ConfigError("body (age, height, weight, gender) shapes the anny body only")
    if cfg.backend == "anny":
        phenotype = cfg.phenotype
        if shaped:
            phenotype = anny_phenotype(
                cfg.phenotype, shape.age_years, shape.height_m, shape.weight_kg, shape.gender
            )
        body = AnnyBody(phenotype, subsample_vertices=cfg.subsample_vertices)
    elif cfg.backend == "smplx":
        body = SmplxBody(
            cfg.resolved_path("smplx_path"),
            cfg.resolved_path("mano_path"),
            cfg.resolved_path("mano_smplx_ids_path"),
            gender=cfg.smplx_gender,
            subsample_vertices=cfg.subsample_vertices,
        )
    else:
        raise ConfigError(f"models.backend must be 'anny' or 'smplx', got '{cfg.backend}'")
    return body.to(cfg.device)


__all__ = [
    "AnnyBody",
    "AnnyHand",
    "ManoHand",
    "SmplxBody",
    "BodyModel",
    "BodyVertexSets",
    "HandModel",
    "JointLimits",
    "ModelOutput",
    "Rig",
    "SubsampledMesh",
    "load_body_model",
]

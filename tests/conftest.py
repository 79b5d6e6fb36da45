from __future__ import annotations

import numpy as np
import pytest
import trimesh

# before any test module imports torch: flexgrasp sets torch's OpenMP spin count, which
# torch reads once, when it loads (flexgrasp/openmp.py)
import flexgrasp  # noqa: F401


@pytest.fixture(scope="module")
def models():
    """The embedded models (each module loads its own, once)."""
    from flexgrasp.config import Config
    from flexgrasp.search import Models

    return Models.load(Config())


@pytest.fixture(scope="module")
def demo_scene():
    from flexgrasp.scene import DEMO_SCENE, load_scene

    return load_scene(DEMO_SCENE)


@pytest.fixture(scope="session")
def anny_body():
    from flexgrasp.models.anny_model import AnnyBody

    return AnnyBody()


@pytest.fixture(scope="session")
def anny_hand(anny_body):
    return anny_body.make_hand_model()


CUPBOARD_BOXES = [  # (extents, centre) of a 0.8 x 0.4 x 1.8 m cupboard, 1-2 cm panels
    ((0.015, 0.4, 1.8), (-0.3925, 0.0, 0.9)),
    ((0.015, 0.4, 1.8), (0.3925, 0.0, 0.9)),
    ((0.8, 0.015, 1.8), (0.0, 0.1925, 0.9)),
    ((0.8, 0.4, 0.01), (0.0, 0.0, 0.005)),
    ((0.8, 0.4, 0.02), (0.0, 0.0, 0.6)),
    ((0.8, 0.4, 0.01), (0.0, 0.0, 1.2)),
    ((0.8, 0.4, 0.01), (0.0, 0.0, 1.795)),
]


def box_sdf(points: np.ndarray, extents, centre) -> np.ndarray:
    """Exact signed distance to an axis-aligned box."""
    q = np.abs(points - np.asarray(centre)) - np.asarray(extents) / 2
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(q.max(axis=1), 0)
    return outside + inside


def cupboard_reference_sdf(points: np.ndarray) -> np.ndarray:
    """Union of boxes: min of box distances (exact outside; exact sign everywhere)."""
    return np.min([box_sdf(points, e, c) for e, c in CUPBOARD_BOXES], axis=0)


def make_cupboard() -> list[trimesh.Trimesh]:
    parts = []
    for extents, centre in CUPBOARD_BOXES:
        b = trimesh.creation.box(extents=extents)
        b.apply_translation(centre)
        parts.append(b)
    return parts


@pytest.fixture(scope="session")
def cupboard_meshes():
    return make_cupboard()


@pytest.fixture(scope="session")
def pose_checks(anny_body):
    from flexgrasp.models.pose_checks import PoseChecks

    return PoseChecks.for_anny(anny_body)

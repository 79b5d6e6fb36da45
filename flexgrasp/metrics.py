"""The FLEX paper's evaluation metrics (supplement, "Evaluation Metrics"), exactly.

Per generated human (one sample of one instance):

- object contact %: share of object vertices with |sd(v, human)| <= sigma;
- object penetration %: share of object vertices with sd(v, human) < -sigma (averaged over
  samples with non-zero contact only, by :func:`aggregate`);
- obstacle penetration %: share of *human* vertices with sd(v, obstacle) < -sigma;
- ground distance: |min z of the human vertices| (cm);
- hand-matching residual: mean distance (mm) between the body's right hand and the grasp
  prior's hand (not in the paper; it tells whether the two priors were actually joined).

Per instance: Div_samp, the mean pairwise L2 vertex-to-vertex distance of its samples (cm).
Over a dataset: Div_all, the same over all samples of all instances.

``sigma`` is a threshold on *squared* distance (m^2), as the official code's kaolin
``point_to_mesh_distance`` returns squared distances: the default 1e-6 m^2 is 1 mm of
distance (docs/method.md, "Metrics"). Signed distances here are exact (libigl closest points,
sign from the generalized winding number); obstacles are *not* thickened for the metrics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from flexgrasp.geometry.sdf import ExactSDF

METRIC_KEYS = (
    "obj_contact_pct",
    "obj_penet_pct",
    "obst_penet_pct",
    "ground_cm",
    "div_samp_cm",
    "hand_match_mm",
)


def sigma_to_metres(sigma: float) -> float:
    """The distance (m) that the squared-distance threshold ``sigma`` (m^2) stands for."""
    if sigma <= 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    return math.sqrt(sigma)


def object_to_human_sd(
    object_vertices: np.ndarray, human_vertices: np.ndarray, human_faces: np.ndarray
) -> np.ndarray:
    """(O,) signed distances (m) of the object's vertices to one human mesh (negative inside)."""
    return ExactSDF.from_arrays(human_vertices, human_faces, margin_m=0.0).query(object_vertices)[0]


def human_to_obstacle_sd(human_vertices: np.ndarray, obstacle_sdf: ExactSDF) -> np.ndarray:
    """(V,) signed distances (m) of the human's vertices to the *unthickened* obstacles."""
    return obstacle_sdf.query(human_vertices)[0] + obstacle_sdf.margin_m


def contact_penetration_from_sd(sd: np.ndarray, sigma: float = 1e-6) -> tuple[float, float]:
    """(% with |sd| <= sigma's distance, % with sd < -sigma's distance)."""
    tol = sigma_to_metres(sigma)
    return float(100 * np.mean(np.abs(sd) <= tol)), float(100 * np.mean(sd < -tol))


def object_contact_penetration(
    object_vertices: np.ndarray,
    human_vertices: np.ndarray,
    human_faces: np.ndarray,
    sigma: float = 1e-6,
) -> tuple[float, float]:
    """(contact %, penetration %) of the object's vertices (O, 3) against one human mesh."""
    sd = object_to_human_sd(object_vertices, human_vertices, human_faces)
    return contact_penetration_from_sd(sd, sigma)


def obstacle_penetration(
    human_vertices: np.ndarray, obstacle_sdf: ExactSDF | None, sigma: float = 1e-6
) -> float:
    """% of human vertices (V, 3) inside the obstacles by more than sigma's distance."""
    if obstacle_sdf is None:
        return 0.0
    v = np.asarray(human_vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        return 0.0
    # only vertices in the obstacles' bounding box can be inside (outside a surface's convex
    # hull the winding number stays below 1/2), so only they are queried: a standing body is
    # mostly in front of the furniture, and each query costs a winding number
    lo, hi = obstacle_sdf.bounds
    in_box = np.all((v >= lo) & (v <= hi), axis=1)
    sd = np.full(len(v), np.inf)
    if in_box.any():
        sd[in_box] = human_to_obstacle_sd(v[in_box], obstacle_sdf)
    return contact_penetration_from_sd(sd, sigma)[1]


def ground_distance_cm(human_vertices: np.ndarray) -> float:
    """|min z| of the human's vertices (V, 3), in cm."""
    return float(100 * abs(np.asarray(human_vertices)[:, 2].min()))


def pairwise_diversity_cm(vertices: np.ndarray) -> float:
    """Mean over pairs i < j of the mean vertex-to-vertex distance between meshes (S, V, 3)
    with the same topology, in cm (0 for fewer than two meshes)."""
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) < 2:
        return 0.0
    total, pairs = 0.0, 0
    for i in range(len(v) - 1):
        total += float(np.linalg.norm(v[i + 1 :] - v[i], axis=-1).mean(1).sum())
        pairs += len(v) - 1 - i
    return 100 * total / pairs


def sample_metrics(
    human_vertices: np.ndarray,
    human_faces: np.ndarray,
    object_vertices: np.ndarray,
    obstacle_sdf: ExactSDF | None,
    hand_residual_m: float | None = None,
    sigma: float = 1e-6,
) -> dict[str, float]:
    """The per-sample metrics of one human (V, 3) grasping the object (O, 3) in a scene."""
    contact, penet = object_contact_penetration(object_vertices, human_vertices, human_faces, sigma)
    out = {
        "obj_contact_pct": contact,
        "obj_penet_pct": penet,
        "obst_penet_pct": obstacle_penetration(human_vertices, obstacle_sdf, sigma),
        "ground_cm": ground_distance_cm(human_vertices),
    }
    if hand_residual_m is not None:
        out["hand_match_mm"] = 1000 * float(hand_residual_m)
    return out


def aggregate(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """Means over samples; object penetration only over samples with non-zero contact (the
    paper's rule). Rows lacking a key are skipped for that key."""
    out: dict[str, float] = {}
    for key in ("obj_contact_pct", "obst_penet_pct", "ground_cm", "hand_match_mm", "div_samp_cm"):
        vals = [r[key] for r in rows if key in r]
        if vals:
            out[key] = float(np.mean(vals))
    touching = [r["obj_penet_pct"] for r in rows if r.get("obj_contact_pct", 0) > 0]
    out["obj_penet_pct"] = float(np.mean(touching)) if touching else 0.0
    return out


def instance_metrics(
    human_vertices: np.ndarray,
    human_faces: np.ndarray,
    object_vertices: np.ndarray,
    obstacle_sdf: ExactSDF | None,
    hand_residuals_m: Sequence[float] | None = None,
    sigma: float = 1e-6,
    threads: int | None = None,
) -> tuple[dict[str, float], list[dict[str, float]]]:
    """(aggregate, per-sample rows) for the samples (S, V, 3) of one instance; the aggregate
    has every key of :data:`METRIC_KEYS`. The samples are measured on up to ``threads``
    threads (None: torch's count), each on its own: the same rows in any case."""

    def measure(i: int) -> dict[str, float]:
        return sample_metrics(
            human_vertices[i],
            human_faces,
            object_vertices,
            obstacle_sdf,
            None if hand_residuals_m is None else hand_residuals_m[i],
            sigma,
        )

    if threads is None:
        threads = torch.get_num_threads()
    threads = max(1, min(threads, len(human_vertices)))
    if threads == 1:
        rows = [measure(i) for i in range(len(human_vertices))]
    else:
        # each sample's hierarchy is built and queried in Warp, which releases the GIL (16
        # samples of the demo: 0.57-0.61 -> 0.39-0.47 s on two threads); the obstacles' own
        # hierarchy is built first, once, not by two threads at the same time
        if obstacle_sdf is not None:
            _ = obstacle_sdf.bvh
        with ThreadPoolExecutor(threads, thread_name_prefix="flexgrasp-metrics") as pool:
            rows = list(pool.map(measure, range(len(human_vertices))))
    agg = aggregate(rows)
    agg["div_samp_cm"] = pairwise_diversity_cm(human_vertices)
    return agg, rows


#: |lateral offset| (cm) beyond which the object counts as on one side of a body
SIDE_OFFSET_CM = 30.0
#: a hand holding an object this far (cm) past the body's midline reaches across the body
CROSS_REACH_CM = 10.0


def object_right_cm(
    pelvis_xy: np.ndarray, right_axis_xy: np.ndarray, object_xy: np.ndarray
) -> np.ndarray:
    """How far the object lies to each body's right (cm; negative: to its left), on the floor
    plane: pelvis_xy (B, 2), right_axis_xy (B, 2) the body's left-to-right direction (any
    length), object_xy (2,)."""
    axis = right_axis_xy / np.maximum(np.linalg.norm(right_axis_xy, axis=-1, keepdims=True), 1e-9)
    return 100.0 * ((object_xy - pelvis_xy) * axis).sum(-1)


def hand_choice(rows: Sequence[dict]) -> dict[str, float]:
    """Which hand the samples grasp with: ``left_hand_pct`` of all, and ``side_hand_pct``, of
    the samples whose object lay more than :data:`SIDE_OFFSET_CM` to one side of the body at
    the start of its search (``start_object_right_cm``), the share grasping with the hand on
    that side (NaN where none did); ``cross_reach_pct``, the share whose object lies, at the
    end, more than :data:`CROSS_REACH_CM` past the body's midline on the other side from the
    grasping hand (a reach across the body). Rows without a hand count as right-handed;
    two-handed rows do not count (NaN when all are)."""
    rows = [r for r in rows if r.get("hand", "right") in ("right", "left")]  # not two-handed
    if not rows:
        return {"left_hand_pct": math.nan, "side_hand_pct": math.nan, "cross_reach_pct": math.nan}
    left = [r.get("hand", "right") == "left" for r in rows]
    sided = [
        (r["start_object_right_cm"] < 0) == is_left
        for r, is_left in zip(rows, left, strict=True)
        if abs(r.get("start_object_right_cm", 0.0)) > SIDE_OFFSET_CM
    ]
    # at the end: the object more than CROSS_REACH_CM past the midline, away from the hand
    crossed = [
        (r["object_right_cm"] if is_left else -r["object_right_cm"]) > CROSS_REACH_CM
        for r, is_left in zip(rows, left, strict=True)
        if "object_right_cm" in r
    ]
    return {
        "left_hand_pct": 100.0 * float(np.mean(left)),
        "side_hand_pct": 100.0 * float(np.mean(sided)) if sided else math.nan,
        "cross_reach_pct": 100.0 * float(np.mean(crossed)) if crossed else math.nan,
    }


#: hands within this distance (mm) of their grasps count as holding it (two-handed grasps)
TWO_HAND_MATCH_MM = 10.0


def two_hand_metrics(rows: Sequence[dict]) -> dict[str, float]:
    """Two-handed samples (rows with ``left_hand_match_mm``): the left hand's mean distance
    to its grasp (mm) and ``both_hands_pct``, the share with both hands within
    :data:`TWO_HAND_MATCH_MM` of their grasps; {} when no row is two-handed."""
    two = [r for r in rows if "left_hand_match_mm" in r]
    if not two:
        return {}
    both = [max(r["hand_match_mm"], r["left_hand_match_mm"]) <= TWO_HAND_MATCH_MM for r in two]
    return {
        "left_hand_match_mm": float(np.mean([r["left_hand_match_mm"] for r in two])),
        "both_hands_pct": 100.0 * float(np.mean(both)),
    }

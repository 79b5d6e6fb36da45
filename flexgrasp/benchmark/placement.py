"""Placing an object on a receptacle by physics: MuJoCo drops it from just above the
support, simulates 5 s, and keeps the pose only if the object is then at rest on that
support (not fallen off, not tipped onto another surface) and, for an object held with both
hands, with room for a hand beside its left and right sides."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from flexgrasp.benchmark.receptacles import Receptacle
from flexgrasp.physics import simulate_drop
from flexgrasp.scene import side_room_m

REST_SECONDS = 5.0


@dataclass
class Placement:
    """world = v @ rotation.T + translation for the object's own (raw file) vertices v."""

    translation: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3)
    state: int
    attempts: int
    support: int = 0  # index into the receptacle's supports


def place_object(
    vertices: np.ndarray,
    pieces: list[np.ndarray],
    receptacle: Receptacle,
    orientation: str,
    rng: np.random.Generator,
    attempts: int = 6,
    hand_room_m: float | None = None,
) -> Placement | None:
    """Drop the object (raw vertices (V, 3)) on the receptacle: ``orientation`` "up" (upright,
    random yaw) or "all" (any rotation). None if no attempt ends at rest on the support.

    hand_room_m: for a two-handed object, the free room (m) its left and right sides (-x, +x:
    the furniture faces -y, where a person stands) must keep out to the furniture
    (:func:`flexgrasp.scene.side_room_m`); the drop position then leaves that room where the
    support is wide enough."""
    if orientation not in ("up", "all"):
        raise ValueError(f"orientation must be 'up' or 'all', got '{orientation}'")
    state = int(rng.integers(len(receptacle.states)))
    choices = receptacle.support_choices(state)
    # one choice: no draw, so that the box furniture's placements stay those of earlier builds
    support = choices[int(rng.integers(len(choices)))] if len(choices) > 1 else choices[0]
    sup = receptacle.supports[support]
    for attempt in range(1, attempts + 1):
        if orientation == "up":
            R0 = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
        else:
            R0 = Rotation.random(random_state=rng).as_matrix()
        v = vertices @ R0.T
        lo, hi = v.min(0), v.max(0)
        if hi[2] - lo[2] > sup.clearance - 0.01:
            continue  # does not fit under whatever is above the support
        half = (hi[:2] - lo[:2]) / 2
        room = np.maximum(np.asarray(sup.size) / 2 - half, 0.0)
        if hand_room_m is not None:  # the support's edges are at most this far from walls
            room[0] = max(room[0] - hand_room_m, 0.0)
        xy = np.asarray(sup.center) + rng.uniform(-1, 1, 2) * room
        t0 = np.array([*(xy - (lo[:2] + hi[:2]) / 2), sup.height + 0.005 - lo[2]])
        R, t, speed, spin = simulate_drop(pieces, receptacle.states[state], R0, t0, REST_SECONDS)
        w = vertices @ R.T + t
        low = w[:, 2].min()
        c = (w.min(0) + w.max(0)) / 2
        inside = np.all(np.abs(c[:2] - np.asarray(sup.center)) <= np.asarray(sup.size) / 2 + 0.03)
        if (
            speed < 0.01
            and spin < 0.1
            and abs(low - sup.height) < 0.015
            and inside
            and np.isfinite(t).all()
            and not _inside_furniture(receptacle, w)
            and (hand_room_m is None or _hand_room(receptacle, state, w) >= hand_room_m)
        ):
            return Placement(t, R, state, attempt, support)
    return None


def _hand_room(receptacle: Receptacle, state: int, vertices: np.ndarray) -> float:
    """The smaller free room (m) beside the placed object's left and right sides (vertices
    (V, 3) of an object meshed finely enough to stand for its surface: the large set's edges
    are 2 cm long)."""
    sdf = receptacle.furniture_sdf or receptacle.state_sdf(state)

    def sd(points: np.ndarray) -> np.ndarray:
        return sdf.query(points)[0]

    x = np.array([1.0, 0.0, 0.0])
    return min(side_room_m(sd, vertices, x), side_room_m(sd, vertices, -x))


def _inside_furniture(receptacle: Receptacle, vertices: np.ndarray, depth_m: float = 0.005) -> bool:
    """A real furniture mesh was not in the simulation: refuse a pose more than ``depth_m``
    inside it (a wall beside the support, a board just above)."""
    sdf = receptacle.furniture_sdf
    return sdf is not None and bool(sdf.query(vertices)[0].min() < -depth_m)

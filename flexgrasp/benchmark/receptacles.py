"""Household furniture built from boxes, with the receptacles (surfaces objects rest on) of
ReplicaCAD's kinds: refrigerator shelves (door open to several angles), kitchen-counter
drawers (open to several depths), the kitchen sink, kitchen-cupboard compartments, a wall
cabinet, table, TV stand, sofa, chair, shelves and more.

Frame: floor z = 0, metres; every piece of furniture stands at the origin with its front
towards -y (a person reaches in from y < 0). Every part is a closed box, so each mesh is
watertight. Dimensions are those of common household furniture (counter 0.9 m high, table
0.75 m, chair seat 0.46 m, fridge 1.8 m, wall cabinet from 1.45 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh


@dataclass(frozen=True)
class Box:
    """A box of ``size`` (x, y, z) centred at ``center``, turned by ``yaw`` (radians) about z."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def mesh(self) -> trimesh.Trimesh:
        m = trimesh.creation.box(extents=self.size)
        T = trimesh.transformations.rotation_matrix(self.yaw, [0, 0, 1])
        T[:3, 3] = self.center
        m.apply_transform(T)
        return m


@dataclass(frozen=True)
class Support:
    """Where objects are dropped: a rectangle of ``size`` (x, y) centred at ``center`` (x, y)
    on the plane z = ``height``, with ``clearance`` (m) free above it."""

    center: tuple[float, float]
    size: tuple[float, float]
    height: float
    clearance: float = 1.0


@dataclass
class Receptacle:
    """A named receptacle: its furniture in each articulation state and the support there.

    Furniture built from boxes is its own physics: ``states`` holds the boxes, ``supports``
    one support per state. A real furniture mesh (``furniture``, one state) is not convex,
    so MuJoCo (which takes convex hulls) drops objects on slabs under its supports instead
    (``states[0]``), ``supports`` lists every support (a placement draws one), and a
    placement that ends inside the real mesh is refused (:attr:`furniture_sdf`)."""

    name: str
    kind: str
    states: list[list[Box]]
    supports: list[Support]
    state_labels: list[str] = field(default_factory=lambda: ["default"])
    furniture: trimesh.Trimesh | None = None
    source: dict = field(default_factory=dict)  # where a real mesh came from (id, licence)

    def mesh(self, state: int = 0) -> trimesh.Trimesh:
        if self.furniture is not None:
            return self.furniture.copy()
        return trimesh.util.concatenate([b.mesh() for b in self.states[state]])

    def support_choices(self, state: int) -> list[int]:
        """Indices into ``supports`` a placement in ``state`` may use."""
        return list(range(len(self.supports))) if self.furniture is not None else [state]

    @property
    def furniture_sdf(self):
        """The exact signed distance to the real mesh (None for box furniture), built once."""
        if self.furniture is None:
            return None
        if getattr(self, "_sdf", None) is None:
            from flexgrasp.geometry.sdf import ExactSDF

            self._sdf = ExactSDF([self.furniture], margin_m=0.0)
        return self._sdf

    def state_sdf(self, state: int):
        """The exact signed distance to the furniture in ``state``, built once per state (the
        placements' attempts all query it)."""
        from flexgrasp.geometry.sdf import ExactSDF

        if getattr(self, "_state_sdfs", None) is None:
            self._state_sdfs = {}
        if state not in self._state_sdfs:
            self._state_sdfs[state] = ExactSDF([self.mesh(state)], margin_m=0.0)
        return self._state_sdfs[state]


def support_slabs(supports: list[Support], margin_m: float = 0.02) -> list[Box]:
    """2 cm thick boxes whose tops are the supports (``margin_m`` larger on every side): what
    MuJoCo drops objects on for a real furniture mesh."""
    return [
        Box(
            (s.center[0], s.center[1], s.height - 0.01),
            (s.size[0] + 2 * margin_m, s.size[1] + 2 * margin_m, 0.02),
        )
        for s in supports
    ]


def _panel_box(x0, x1, y0, y1, z0, z1) -> Box:
    return Box(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2), (x1 - x0, y1 - y0, z1 - z0))


def _open_box(x0, x1, y0, y1, z0, z1, t=0.015, top=False) -> list[Box]:
    """Bottom, back, front and two sides of a box of walls ``t`` thick (a drawer, a basin)."""
    parts = [
        _panel_box(x0, x1, y0, y1, z0, z0 + t),
        _panel_box(x0, x1, y1 - t, y1, z0, z1),
        _panel_box(x0, x1, y0, y0 + t, z0, z1),
        _panel_box(x0, x0 + t, y0, y1, z0, z1),
        _panel_box(x1 - t, x1, y0, y1, z0, z1),
    ]
    if top:
        parts.append(_panel_box(x0, x1, y0, y1, z1 - t, z1))
    return parts


# ---------------------------------------------------------------- refrigerator
FRIDGE_DOOR_DEG = (90.0, 120.0, 150.0)


def fridge() -> list[Receptacle]:
    """0.75 x 0.70 x 1.80 m, 4 cm walls, shelves at 0.75 and 1.25 m, door hinged at the
    right front edge, open to 90, 120 or 150 degrees."""
    w, d, h, t = 0.75, 0.70, 1.80, 0.04
    x0, x1, y0, y1 = -w / 2, w / 2, 0.0, d
    body = [
        _panel_box(x0, x0 + t, y0, y1, 0.0, h),
        _panel_box(x1 - t, x1, y0, y1, 0.0, h),
        _panel_box(x0, x1, y1 - t, y1, 0.0, h),
        _panel_box(x0, x1, y0, y1, 0.0, 0.10),  # base with the compressor
        _panel_box(x0, x1, y0, y1, h - t, h),
        _panel_box(x0 + t, x1 - t, y0 + 0.02, y1 - t, 0.75, 0.77),  # middle shelf
        _panel_box(x0 + t, x1 - t, y0 + 0.02, y1 - t, 1.25, 1.27),  # top shelf
    ]
    states = []
    for deg in FRIDGE_DOOR_DEG:
        yaw = math.radians(deg)  # closed door lies along -x from the hinge; opens outward
        cx, cy = x1 - (w / 2) * math.cos(yaw), -t / 2 - (w / 2) * math.sin(yaw)
        states.append(body + [Box((cx, cy, h / 2), (w, t, h), yaw)])
    labels = [f"door_{int(d)}deg" for d in FRIDGE_DOOR_DEG]
    inner = ((0.0, d / 2), (w - 2 * t - 0.04, d - t - 0.08))
    out = []
    for name, z, clear in (
        ("fridge_bottom", 0.10, 0.63),
        ("fridge_middle", 0.77, 0.46),
        ("fridge_top", 1.27, 0.47),
    ):
        sup = Support(inner[0], inner[1], z, clear)
        out.append(Receptacle(name, "fridge", states, [sup] * len(states), labels))
    return out


# ---------------------------------------------------------------- kitchen counter + drawers
DRAWER_OPEN_M = (0.20, 0.30, 0.40)
_DRAWER_ROWS = {"top": (0.66, 0.84), "middle": (0.40, 0.62), "bottom": (0.12, 0.36)}


def counter_drawers() -> list[Receptacle]:
    """A 1.2 x 0.6 x 0.9 m counter with two columns of three drawers (0.5 x 0.5 m inside),
    each pulled out by 0.2, 0.3 or 0.4 m; the other drawers stay closed."""
    w, d, h, t = 1.2, 0.6, 0.9, 0.02
    carcass = [
        _panel_box(-w / 2, -w / 2 + t, 0, d, 0, h - 0.03),
        _panel_box(w / 2 - t, w / 2, 0, d, 0, h - 0.03),
        _panel_box(-t / 2, t / 2, 0, d, 0, h - 0.03),
        _panel_box(-w / 2, w / 2, d - t, d, 0, h - 0.03),
        _panel_box(-w / 2, w / 2, 0.03, d, 0, 0.10),  # plinth
        _panel_box(-w / 2 - 0.02, w / 2 + 0.02, -0.02, d, h - 0.03, h),  # worktop
    ]
    out = []
    for side, (xa, xb) in (("left", (-w / 2 + t, -t / 2)), ("right", (t / 2, w / 2 - t))):
        for row, (za, zb) in _DRAWER_ROWS.items():
            states, supports = [], []
            for pull in DRAWER_OPEN_M:
                boxes = list(carcass)
                for side2, (xa2, xb2) in (
                    ("left", (-w / 2 + t, -t / 2)),
                    ("right", (t / 2, w / 2 - t)),
                ):
                    for row2, (za2, zb2) in _DRAWER_ROWS.items():
                        dy = -pull if (side2, row2) == (side, row) else 0.0
                        boxes += _open_box(
                            xa2 + 0.005, xb2 - 0.005, 0.01 + dy, d - 0.03 + dy, za2, zb2
                        )
                        boxes.append(_panel_box(xa2, xb2, -0.02 + dy, 0.01 + dy, za2, zb2))
                states.append(boxes)
                inner_y = (0.03 - pull, d - 0.05 - pull)
                supports.append(
                    Support(
                        ((xa + xb) / 2, sum(inner_y) / 2),
                        (xb - xa - 0.05, inner_y[1] - inner_y[0] - 0.02),
                        za + 0.015,
                        zb - za - 0.03,
                    )
                )
            labels = [f"open_{int(p * 100)}cm" for p in DRAWER_OPEN_M]
            out.append(
                Receptacle(f"counter_drawer_{row}_{side}", "counter", states, supports, labels)
            )
    return out


def kitchen_sink() -> Receptacle:
    """A 1.2 x 0.6 x 0.9 m counter with a 0.5 x 0.4 x 0.2 m basin."""
    w, d, h = 1.2, 0.6, 0.9
    bx0, bx1, by0, by1 = -0.25, 0.25, 0.08, 0.48
    boxes = [
        _panel_box(-w / 2, w / 2, 0.03, d, 0, h - 0.25),  # cabinet below the basin
        _panel_box(-w / 2, bx0, -0.02, d, h - 0.03, h),
        _panel_box(bx1, w / 2, -0.02, d, h - 0.03, h),
        _panel_box(bx0, bx1, -0.02, by0, h - 0.03, h),
        _panel_box(bx0, bx1, by1, d, h - 0.03, h),
        _panel_box(-w / 2, bx0, 0.03, d, h - 0.25, h - 0.03),
        _panel_box(bx1, w / 2, 0.03, d, h - 0.25, h - 0.03),
    ]
    boxes += _open_box(bx0, bx1, by0, by1, h - 0.22, h - 0.03)
    sup = Support((0.0, (by0 + by1) / 2), (bx1 - bx0 - 0.06, by1 - by0 - 0.06), h - 0.205, 0.6)
    return Receptacle("kitchen_sink", "sink", [boxes], [sup])


# ---------------------------------------------------------------- cupboards, shelves
def kitchen_cupboard() -> list[Receptacle]:
    """1.0 x 0.45 x 2.0 m, open front, a middle divider, shelves at 0.05, 0.70, 1.35 m."""
    w, d, h, t = 1.0, 0.45, 2.0, 0.02
    boxes = [
        _panel_box(-w / 2, -w / 2 + t, 0, d, 0, h),
        _panel_box(w / 2 - t, w / 2, 0, d, 0, h),
        _panel_box(-t / 2, t / 2, 0, d, 0, h),
        _panel_box(-w / 2, w / 2, d - t, d, 0, h),
        _panel_box(-w / 2, w / 2, 0, d, h - t, h),
    ]
    levels = {"bottom": 0.05, "middle": 0.70, "top": 1.35}
    for z in levels.values():
        boxes.append(_panel_box(-w / 2 + t, w / 2 - t, 0, d - t, z - t, z))
    out = []
    for side, cx in (("left", -w / 4), ("right", w / 4)):
        for row, z in levels.items():
            clear = (h - t - z) if row == "top" else 0.63
            sup = Support((cx, d / 2), (w / 2 - 2 * t - 0.04, d - t - 0.06), z, clear)
            out.append(Receptacle(f"cupboard_{row}_{side}", "cupboard", [boxes], [sup]))
    return out


def wall_cabinet() -> list[Receptacle]:
    """0.8 x 0.35 x 0.7 m, open front, mounted 1.45 m up above a 0.9 m counter; its bottom
    and its shelf at 1.80 m."""
    w, d, t, z0, z1 = 0.8, 0.35, 0.018, 1.45, 2.15
    boxes = [
        _panel_box(-w / 2, -w / 2 + t, 0, d, z0, z1),
        _panel_box(w / 2 - t, w / 2, 0, d, z0, z1),
        _panel_box(-w / 2, w / 2, d - t, d, z0, z1),
        _panel_box(-w / 2, w / 2, 0, d, z0, z0 + t),
        _panel_box(-w / 2, w / 2, 0, d, z1 - t, z1),
        _panel_box(-w / 2 + t, w / 2 - t, 0, d - t, 1.80 - t, 1.80),
        _panel_box(-0.6, 0.6, 0.0, 0.6, 0.0, 0.9),  # the counter below
    ]
    size = (w - 2 * t - 0.04, d - t - 0.05)
    low = Support((0.0, d / 2), size, z0 + t, 1.80 - t - z0 - t)
    high = Support((0.0, d / 2), size, 1.80, z1 - t - 1.80)
    return [
        Receptacle("wall_cabinet", "wall_cabinet", [boxes], [low]),
        Receptacle("wall_cabinet_top", "wall_cabinet", [boxes], [high]),
    ]


def shelves() -> list[Receptacle]:
    """A 0.8 x 0.3 x 1.9 m bookshelf, shelves at 0.30, 1.10 and 1.50 m (among others)."""
    w, d, h, t = 0.8, 0.3, 1.9, 0.02
    boxes = [
        _panel_box(-w / 2, -w / 2 + t, 0, d, 0, h),
        _panel_box(w / 2 - t, w / 2, 0, d, 0, h),
        _panel_box(-w / 2, w / 2, d - t, d, 0, h),
        _panel_box(-w / 2, w / 2, 0, d, h - t, h),
    ]
    zs = [0.05, 0.30, 0.70, 1.10, 1.50]
    for z in zs:
        boxes.append(_panel_box(-w / 2 + t, w / 2 - t, 0, d - t, z - t, z))
    out = []
    for name, z in (("shelves_low", 0.30), ("shelves_middle", 1.10), ("shelves_high", 1.50)):
        nxt = min([zz for zz in zs if zz > z] + [h - t])
        sup = Support((0.0, d / 2), (w - 2 * t - 0.04, d - t - 0.05), z, nxt - t - z)
        out.append(Receptacle(name, "shelves", [boxes], [sup]))
    return out


# ---------------------------------------------------------------- tables and seats
def _table(name, kind, w, d, h, top_t=0.03, legs=0.05) -> Receptacle:
    boxes = [_panel_box(-w / 2, w / 2, 0, d, h - top_t, h)]
    for x in (-w / 2 + legs / 2, w / 2 - legs / 2):
        for y in (legs / 2, d - legs / 2):
            boxes.append(Box((x, y, (h - top_t) / 2), (legs, legs, h - top_t)))
    return Receptacle(name, kind, [boxes], [Support((0.0, d / 2), (w - 0.1, d - 0.1), h)])


def _block(name, kind, w, d, h) -> Receptacle:
    boxes = [_panel_box(-w / 2, w / 2, 0, d, 0, h)]
    return Receptacle(name, kind, [boxes], [Support((0.0, d / 2), (w - 0.1, d - 0.1), h)])


def sofa() -> Receptacle:
    """2.0 x 0.9 m, seat cushion 0.45 m high, backrest to 0.85 m, armrests 0.62 m."""
    boxes = [
        _panel_box(-1.0, 1.0, 0.0, 0.9, 0.0, 0.45),
        _panel_box(-1.0, 1.0, 0.7, 0.9, 0.45, 0.85),
        _panel_box(-1.0, -0.8, 0.0, 0.7, 0.45, 0.62),
        _panel_box(0.8, 1.0, 0.0, 0.7, 0.45, 0.62),
    ]
    return Receptacle("sofa", "sofa", [boxes], [Support((0.0, 0.35), (1.5, 0.55), 0.45)])


def chair() -> Receptacle:
    """Seat 0.45 x 0.45 m at 0.46 m, backrest to 0.9 m."""
    boxes = [
        _panel_box(-0.225, 0.225, 0.0, 0.45, 0.43, 0.46),
        _panel_box(-0.225, 0.225, 0.42, 0.45, 0.46, 0.90),
    ]
    for x in (-0.2, 0.2):
        for y in (0.025, 0.425):
            boxes.append(Box((x, y, 0.215), (0.04, 0.04, 0.43)))
    return Receptacle("chair", "chair", [boxes], [Support((0.0, 0.2), (0.35, 0.3), 0.46)])


def desk() -> Receptacle:
    """1.4 x 0.7 m top at 0.74 m on two side panels."""
    boxes = [
        _panel_box(-0.7, 0.7, 0.0, 0.7, 0.71, 0.74),
        _panel_box(-0.7, -0.68, 0.0, 0.7, 0.0, 0.71),
        _panel_box(0.68, 0.7, 0.0, 0.7, 0.0, 0.71),
    ]
    return Receptacle("desk", "desk", [boxes], [Support((0.0, 0.35), (1.3, 0.6), 0.74)])


def all_receptacles() -> list[Receptacle]:
    """The 29 receptacles of the benchmark, in a fixed order."""
    return [
        *fridge(),
        *counter_drawers(),
        kitchen_sink(),
        *kitchen_cupboard(),
        *wall_cabinet(),
        *shelves(),
        _table("table", "table", 1.2, 0.8, 0.75),
        _table("coffee_table", "table", 1.0, 0.6, 0.42),
        _block("tv_stand", "tv_stand", 1.5, 0.45, 0.50),
        _block("counter_top", "counter", 1.5, 0.8, 0.90),
        _block("nightstand", "nightstand", 0.45, 0.40, 0.55),
        sofa(),
        chair(),
        desk(),
    ]


def receptacle_by_name() -> dict[str, Receptacle]:
    return {r.name: r for r in all_receptacles()}


def support_corners(sup: Support) -> np.ndarray:
    """(4, 3) corners of a support rectangle."""
    (cx, cy), (sx, sy) = sup.center, sup.size
    return np.array(
        [
            [cx + a * sx / 2, cy + b * sy / 2, sup.height]
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )

"""Whole rooms of real furniture: a kitchen, a living room or a bedroom of 5-15 Sweet Home 3D
models along two walls and in the middle, every support of every piece a place for the
object, the person left to find free floor among them.

A room is drawn from a seed: its size (3.5-5 x 3.5-4.5 m), then for each role of its
template the pieces (a random pick among the catalog models that role names, reserved ids
never), placed left to right along the back wall (facing -y) and the left wall (facing +x),
in the middle (a table with chairs around it, a coffee table before a sofa) and in the
corners (plants), each turned by a multiple of 90 degrees and kept only where its footprint
overlaps nothing placed before (5 cm apart). The walls (10 cm thick, 2.6 m high) are part
of the room's mesh; the front and right sides stay open.

Frame: z up, metres, the room's centre at the origin, its floor z = 0.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from functools import cache

import numpy as np
import trimesh

from flexgrasp.benchmark.receptacles import Receptacle, Support, support_slabs
from flexgrasp.benchmark.sh3d import (
    CatalogEntry,
    load_furniture,
    read_catalog,
)
from flexgrasp.benchmark.supports import find_supports

KINDS = ("kitchen", "living_room", "bedroom")
WALL_HEIGHT_M, WALL_THICKNESS_M, GAP_M = 2.6, 0.10, 0.05
MIN_PIECES = 5


@dataclass(frozen=True)
class Role:
    """Pieces of one kind in a room: where they go (``wall``, ``centre``, ``around`` the
    centre piece, ``corner``), which catalog names or ids (regex, case-insensitive) they may
    be and how many (inclusive range)."""

    where: str
    names: str
    count: tuple[int, int]


TEMPLATES: dict[str, list[Role]] = {
    "kitchen": [
        Role(
            "wall", r"lower cabinet|drawers cabinet|sink cabinet|high cabinet|fridge|oven", (4, 7)
        ),
        Role("centre", r"^table$|kitchen table|round table|wooden table", (1, 1)),
        Role("around", r"^chair$|oak chair|plastic chair|chair with cushion", (2, 4)),
        Role("corner", r"plant", (0, 1)),
    ],
    "living_room": [
        Role("wall", r"bookcase|shelves|dresser|chest|tv 16|piano|cupboard", (3, 5)),
        Role("centre", r"coffee table", (1, 1)),
        Role("around", r"sofa|armchair", (1, 2)),
        Role("corner", r"plant", (1, 3)),
    ],
    "bedroom": [
        Role("wall", r"^bed$", (1, 1)),
        Role("wall", r"bedside|night", (1, 2)),
        Role("wall", r"wardrobe|dresser|chest|desk|cupboard|shelves", (2, 4)),
        Role("centre", r"^chair$|armchair|stool", (0, 1)),
        Role("corner", r"plant", (1, 2)),
    ],
}


@dataclass
class Piece:
    entry: CatalogEntry
    mesh: trimesh.Trimesh  # in the room
    supports: list[Support]  # in the room
    footprint: np.ndarray  # (2, 2) min / max xy


@cache
def _pool(names: str) -> tuple[CatalogEntry, ...]:
    pattern = re.compile(names, re.I)
    return tuple(
        e
        for e in sorted(read_catalog(), key=lambda e: e.id)
        if not e.reserved
        and (pattern.search(e.name) or pattern.search(e.id))
        and e.category in ("Kitchen", "Living room", "Bedroom", "Office", "Bathroom")
    )


@cache
def _model(entry: CatalogEntry) -> tuple[trimesh.Trimesh, tuple[Support, ...]]:
    mesh = load_furniture(entry)
    return mesh, tuple(find_supports(mesh))


def _turn(mesh: trimesh.Trimesh, supports, quarter: int, xy: np.ndarray):
    """The piece turned by ``quarter`` x 90 degrees about z (its front, -y, then faces
    -y, +x, +y or -x), then moved so that its footprint's centre is at ``xy``."""
    angle = quarter * np.pi / 2
    c, s = round(np.cos(angle)), round(np.sin(angle))
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)
    v = np.asarray(mesh.vertices) @ R.T
    shift = np.r_[xy - (v[:, :2].min(0) + v[:, :2].max(0)) / 2, 0.0]
    v = v + shift
    turned = []
    for sup in supports:
        centre = R[:2, :2] @ np.asarray(sup.center) + shift[:2]
        size = sup.size if quarter % 2 == 0 else sup.size[::-1]
        turned.append(
            Support((float(centre[0]), float(centre[1])), tuple(size), sup.height, sup.clearance)
        )
    out = trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
    return out, turned, np.stack([v[:, :2].min(0), v[:, :2].max(0)])


def _free(footprint: np.ndarray, placed: list[np.ndarray], room: np.ndarray) -> bool:
    lo, hi = footprint
    if (lo < room[0] - 1e-9).any() or (hi > room[1] + 1e-9).any():
        return False
    return all((lo >= p[1] + GAP_M).any() or (hi <= p[0] - GAP_M).any() for p in placed)


def compose_room(
    kind: str,
    seed: int,
    name: str | None = None,
    template: list[Role] | None = None,
    size_m: tuple[float, float] | None = None,
) -> Receptacle:
    """One room of ``kind`` (:data:`KINDS`, or any label with ``template``) drawn from
    ``seed`` (module docstring) as a :class:`Receptacle` of real furniture: the whole room
    as its mesh, every piece's supports, the pieces' ids and licences in ``source``.
    size_m: (width, depth) instead of a drawn size."""
    if template is None and kind not in TEMPLATES:
        raise ValueError(f"room kind must be one of {list(TEMPLATES)}, got '{kind}'")
    roles = template if template is not None else TEMPLATES[kind]
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(kind.encode())]))
    width, depth = rng.uniform(3.5, 5.0), rng.uniform(3.5, 4.5)
    if size_m is not None:
        width, depth = size_m
    room = np.array([[-width / 2, -depth / 2], [width / 2, depth / 2]])
    inner = room + [[WALL_THICKNESS_M, 0], [0, -WALL_THICKNESS_M]]  # inside the two walls
    pieces: list[Piece] = []
    footprints: list[np.ndarray] = []
    wall_cursor = {"back": inner[0, 0] + 0.05, "left": inner[1, 1] - 0.05}
    centre_piece: Piece | None = None
    for role in roles:
        pool = _pool(role.names)
        if not pool:
            continue
        for _ in range(int(rng.integers(role.count[0], role.count[1] + 1))):
            entry = pool[int(rng.integers(len(pool)))]
            mesh, supports = _model(entry)
            for _attempt in range(4):
                placed = _place(
                    role.where, mesh, supports, rng, inner, wall_cursor, centre_piece, footprints
                )
                if placed is None:
                    break
                turned, turned_sups, footprint = placed
                if _free(footprint, footprints, inner):
                    piece = Piece(entry, turned, turned_sups, footprint)
                    pieces.append(piece)
                    footprints.append(footprint)
                    if role.where == "wall":
                        _advance(wall_cursor, footprint, inner)
                    if role.where == "centre":
                        centre_piece = piece
                    break
    walls = [
        _wall(room[0, 0], room[1, 0], inner[1, 1], room[1, 1]),  # back
        _wall(room[0, 0], inner[0, 0], room[0, 1], room[1, 1]),  # left
    ]
    mesh = trimesh.util.concatenate([p.mesh for p in pieces] + walls)
    supports = [s for p in pieces for s in p.supports]
    return Receptacle(
        name=name or f"room_{kind.replace('_', '-')}-{seed}",
        kind=f"room_{kind}",
        states=[support_slabs(supports)],
        supports=supports,
        furniture=mesh,
        source={
            "id": f"room {kind} seed {seed}",
            "name": f"{kind.replace('_', ' ')} ({width:.1f} x {depth:.1f} m)",
            "pieces": [p.entry.id for p in pieces],
            "footprints_m": [np.round(p.footprint, 4).tolist() for p in pieces],
            "licenses": sorted({p.entry.license for p in pieces}),
            "creators": sorted({p.entry.creator for p in pieces}),
            "faces": len(mesh.faces),
            "support_heights_m": [round(s.height, 3) for s in supports],
        },
    )


def _wall(x0, x1, y0, y1) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(x1 - x0, y1 - y0, WALL_HEIGHT_M))
    return box.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, WALL_HEIGHT_M / 2))


def _place(where, mesh, supports, rng, inner, cursor, centre_piece, footprints):
    """(turned mesh, supports, footprint) for one piece, or None when it has no room."""
    size = mesh.extents[:2]
    if where == "wall":
        # the back wall first, then the left one
        if cursor["back"] + size[0] <= inner[1, 0] - 0.8:
            x = cursor["back"] + size[0] / 2 + rng.uniform(0, 0.2)
            return _turn(mesh, supports, 0, np.array([x, inner[1, 1] - size[1] / 2]))
        top = cursor["left"]
        for fp in footprints:  # below what stands in the left wall's strip (the corner)
            if fp[0, 0] < inner[0, 0] + size[1] + GAP_M:
                top = min(top, float(fp[0, 1]) - GAP_M)
        if top - size[0] >= inner[0, 1] + 0.8:
            y = top - size[0] / 2 - rng.uniform(0, 0.2)
            return _turn(mesh, supports, 1, np.array([inner[0, 0] + size[1] / 2, y]))
        return None
    if where == "centre":
        centre = (inner[0] + inner[1]) / 2 + rng.uniform(-0.2, 0.2, 2) - [0, 0.3]
        return _turn(mesh, supports, int(rng.integers(2)) * 2, centre)
    if where == "around":
        if centre_piece is None:
            return None
        lo, hi = centre_piece.footprint
        side = int(rng.integers(4))  # the side of the centre piece it stands at, facing it
        mid = (lo + hi) / 2
        reach = (hi - lo) / 2 + size[1] / 2 + 0.1
        offsets = [(0, -reach[1]), (reach[0], 0), (0, reach[1]), (-reach[0], 0)]
        along = rng.uniform(-0.3, 0.3)
        offset = np.array(offsets[side]) + (np.array([along, 0]) if side % 2 == 0 else [0, along])
        # front (-y) toward the centre piece: below it 2 (front +y), right 3, above 0, left 1
        quarter = [2, 3, 0, 1][side]
        return _turn(mesh, supports, quarter, mid + offset)
    # a corner: front left or back right, turned at random
    corners = [
        np.array([inner[0, 0] + size[0] / 2 + 0.05, inner[0, 1] + size[1] / 2 + 0.05]),
        np.array([inner[1, 0] - size[0] / 2 - 0.05, inner[1, 1] - size[1] / 2 - 0.05]),
        np.array([inner[1, 0] - size[0] / 2 - 0.05, inner[0, 1] + size[1] / 2 + 0.05]),
    ]
    return _turn(mesh, supports, 0, corners[int(rng.integers(len(corners)))])


def _advance(cursor: dict, footprint: np.ndarray, inner: np.ndarray) -> None:
    if footprint[1, 1] >= inner[1, 1] - 1e-6:  # on the back wall
        cursor["back"] = float(footprint[1, 0]) + GAP_M
    else:
        cursor["left"] = float(footprint[0, 1]) - GAP_M


def room_receptacles(count: int, seed: int = 0) -> list[Receptacle]:
    """``count`` rooms, the kinds in turn (kitchen, living room, bedroom, ...), room ``i``
    drawn from ``(seed, i)``; rooms without any support or of fewer than :data:`MIN_PIECES`
    pieces are skipped (and replaced by the next draw)."""
    out, i = [], 0
    while len(out) < count and i < 10 * count + 10:
        kind = KINDS[i % len(KINDS)]
        room = compose_room(kind, seed * 1000 + i, name=f"room_{kind.replace('_', '-')}-{i:02d}")
        if room.supports and len(room.source["pieces"]) >= MIN_PIECES:
            out.append(room)
        i += 1
    return out


__all__ = ["KINDS", "TEMPLATES", "compose_room", "room_receptacles"]

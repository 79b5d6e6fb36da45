"""A grasping scene: the object to grasp and the obstacles around it, in the world frame
(z up, metres, floor z = 0).

Scenes are written in YAML; paths are relative to the file::

    units: m                      # of every mesh, position and size in the file (m, cm, mm)
    object:
      grab: mug                   # a GRAB object (from myosuite 2.12.2), or
      # mesh: my_mug.ply          # any mesh file (OBJ, PLY, STL, GLB, OFF)
      position: [0.0, -0.12, 0.94]  # where the object's bounding-box centre goes
      rotation_deg: [0, 0, 90]    # extrinsic x, y, z rotations (degrees), optional
    obstacles:
      - mesh: cupboard.glb        # a mesh, placed like the object
        position: [0, 0, 0]
      - box: [0.8, 0.4, 0.02]     # or a box of these sides, centred at position
        position: [0.0, 0.0, 0.9]

or one file for the whole scene (glTF / GLB / OBJ), the object picked by its node's (or
mesh's) name and every other part an obstacle::

    scene_file: kitchen.glb       # y-up like every glTF file (up: z for a z-up file)
    units: m
    object:
      scene_node: mug_01
    obstacles:                    # optional: more, as above
      - box: [0.8, 0.4, 0.02]
        position: [0.0, 0.0, 0.9]

``load_scene`` raises :class:`SceneError` naming the file and the entry for anything it
cannot use; :func:`check_object` and :func:`check_surroundings` tell why a scene cannot be
solved before any search (the search runs both).
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from flexgrasp.config import BodyConfig, checked_value, read_yaml_file, short_repr
from flexgrasp.data import DEMO_SCENE
from flexgrasp.data.objects import GRAB_OBJECTS, load_object
from flexgrasp.errors import ConfigError, FlexgraspError, MeshError
from flexgrasp.geometry.mesh_io import (
    MAX_EXTENT_M,
    MIN_EXTENT_M,
    UNIT_SCALE,
    ScenePart,
    load_mesh,
    load_scene_parts,
    oriented_extents,
    validate_mesh,
)
from flexgrasp.geometry.sampling import fibonacci_sphere

#: limits of what the embedded right hand can hold and a standing adult can reach
MAX_GRIP_WIDTH_M = 0.16  # the object's smallest side must fit in the hand
MAX_OBJECT_EXTENT_M = 0.80  # its largest side must be something one hand lifts
MAX_TWO_HAND_WIDTH_M = 0.60  # two hands hold an object up to about shoulder width between them
#: ``hand: auto`` takes an object with both hands when it spans more than this (m) in two
#: directions (a box or a basin; every GRAB object spans at most 0.15 m in its second)
TWO_HAND_SPAN_M = 0.20
#: a two-handed grasp holds the object by two opposite sides: each needs this much free room
#: (m) beside it, out to the nearest obstacle. The embedded hand's palm is 4.3 cm thick
#: (fingers flat), the obstacles are thickened by 5 mm, and a palm pressed flat on a side
#: still tilts a little: 6 cm. A box wedged into a compartment is slid out before anyone can
#: hold it by its sides.
TWO_HAND_ROOM_M = 0.06
#: the hand gets there on a straight way out this long (m): the forearm and most of the upper
#: arm, from a shoulder outside the furniture
ARM_WAY_M = 0.7
ARM_STEPS = np.arange(0.01, ARM_WAY_M + 1e-9, 0.01)
MAX_REACH_HEIGHT_M = 2.20  # the object's lowest point must be at most this high
#: the mean adult's flat-footed reach (m, shoulder height + arm at rest): other bodies reach
#: MAX_REACH_HEIGHT_M scaled by their own flat-footed reach over this
MEAN_ADULT_FLAT_REACH_M = 1.94
#: the body stands within this of the object, horizontally (arm, shoulder and a lean)
MAX_REACH_DISTANCE_M = 1.30
#: every coordinate of a scene within this of the origin: float32 (the search's precision)
#: spaces numbers 0.06 mm apart at 1 km, finer than the 1 mm contact threshold
MAX_COORD_M = 1000.0


class SceneError(FlexgraspError, ValueError):
    """A scene file or scene description cannot be used."""


@dataclass
class Scene:
    """object_mesh: the object in the world (metres); obstacles: meshes in the world.

    name: a short label for outputs; source: the file it came from, if any.
    """

    object_mesh: trimesh.Trimesh
    obstacles: list[trimesh.Trimesh] = field(default_factory=list)
    name: str = "scene"
    source: str | None = None
    object_name: str = "object"
    #: the body's shape the scene asks for, as the configuration's ``body`` section (keys
    #: age_years, height_m, weight_kg, gender); the configuration's own values win
    body: dict[str, float] = field(default_factory=dict)
    #: the grasping hand the scene asks for (:data:`HANDS`; None: the configuration's
    #: ``search.hand``, else right); the configuration's own value wins
    hand: str | None = None

    @property
    def object_center(self) -> np.ndarray:
        """(3,) the object's bounding-box centre (metres)."""
        return self.object_mesh.bounds.mean(0)

    def mirrored(self, plane_x: float) -> Scene:
        """The scene reflected about the vertical plane x = ``plane_x`` (metres): the world in
        which a left-hand grasp is a right-hand one (``models/mirror.py``)."""

        def reflect(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
            v = np.array(mesh.vertices, dtype=np.float64)
            v[:, 0] = 2.0 * plane_x - v[:, 0]
            return trimesh.Trimesh(v, np.asarray(mesh.faces)[:, ::-1], process=False)

        return dataclasses.replace(
            self,
            object_mesh=reflect(self.object_mesh),
            obstacles=[reflect(o) for o in self.obstacles],
            name=f"{self.name} (mirrored)",
        )

    def obstacle_mesh(self) -> trimesh.Trimesh | None:
        """All obstacles as one mesh (None without obstacles)."""
        if not self.obstacles:
            return None
        return trimesh.util.concatenate(self.obstacles)


#: the keys of an object or obstacle entry, and of the file's top level
ENTRY_KEYS = ("mesh", "grab", "box", "scene_node", "position", "rotation_deg", "rotation_matrix")
TOP_KEYS = ("name", "units", "scene_file", "up", "object", "obstacles", "body", "hand")
#: the grasping hands a scene may ask for
HANDS = ("right", "left", "auto", "both")


def _unknown_keys(given, known: tuple[str, ...], where: str) -> None:
    """A misspelled key is an error naming it and the closest valid one (a silently
    ignored ``positon:`` would put an obstacle at the origin)."""
    for key in given:
        if key in known:
            continue
        close = difflib.get_close_matches(str(key), known, n=1, cutoff=0.5)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise SceneError(f"{where}: unknown key '{key}'; {hint}valid keys: {list(known)}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _numbers(value: Any, rows: int | None = None) -> np.ndarray | None:
    """Three numbers (``rows`` None) or ``rows`` lists of three, as float64; None for
    anything else. Shapes are checked before numpy sees the value: YAML aliases can nest a
    billion items in a few lines."""
    if rows is None:
        items = value if isinstance(value, (list, tuple)) and len(value) == 3 else None
        if items is None or not all(_is_number(x) for x in items):
            return None
        try:
            return np.array(items, dtype=np.float64)
        except OverflowError:  # a 400-digit integer
            return None
    if not isinstance(value, (list, tuple)) or len(value) != rows:
        return None
    out = [_numbers(row) for row in value]
    return None if any(r is None for r in out) else np.stack(out)


def _rotation(entry: dict, where: str) -> np.ndarray:
    if "rotation_deg" in entry and "rotation_matrix" in entry:
        raise SceneError(f"{where}: give rotation_deg or rotation_matrix, not both")
    if "rotation_matrix" in entry:
        R = _numbers(entry["rotation_matrix"], rows=3)
        if (
            R is None
            or not np.isfinite(R).all()
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-4)
            or np.linalg.det(R) < 0
        ):
            raise SceneError(
                f"{where}: rotation_matrix must be a 3x3 rotation, 3 rows of 3 numbers "
                "(orthonormal, determinant +1: a mirror would turn the mesh inside out)"
            )
        return R
    angles = _vector(entry, "rotation_deg", where, [0.0, 0.0, 0.0])
    return Rotation.from_euler("xyz", angles, degrees=True).as_matrix()


def _vector(entry: dict, key: str, where: str, default=None) -> np.ndarray:
    value = entry.get(key, default)
    if value is None:
        raise SceneError(f"{where}: '{key}' is missing")
    out = _numbers(value)
    if out is None:
        raise SceneError(f"{where}: '{key}' must be three numbers, got {short_repr(value)}")
    if not np.isfinite(out).all():
        raise SceneError(f"{where}: '{key}' must be finite, got {short_repr(value)}")
    return out


def _mesh_path(value: Any, base: Path, where: str) -> Path:
    """The mesh file an entry names (``~`` expanded, relative to the scene file)."""
    if not isinstance(value, str) or not value.strip():
        raise SceneError(f"{where}: 'mesh' must be a file name, got {short_repr(value)}")
    try:
        path = Path(value).expanduser()
    except RuntimeError:  # ~user that does not exist
        raise SceneError(f"{where}: cannot expand '{value[:80]}': no such home folder") from None
    return path if path.is_absolute() else base / path


def _place(mesh: trimesh.Trimesh, entry: dict, scale: float, where: str, center: bool):
    """Rotate about the mesh's bounding-box centre (object) or origin, then translate."""
    R = _rotation(entry, where)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    pivot = v.min(0) * 0.5 + v.max(0) * 0.5 if center else np.zeros(3)
    position = _vector(entry, "position", where, [0.0, 0.0, 0.0]) * scale
    v = (v - pivot) @ R.T + position
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def _entry_mesh(entry: Any, base: Path, units: str, where: str) -> tuple[trimesh.Trimesh, str]:
    if not isinstance(entry, dict):
        raise SceneError(f"{where}: must be a mapping with 'mesh', 'grab' or 'box'")
    _unknown_keys(entry, ENTRY_KEYS, where)
    kinds = [k for k in ("mesh", "grab", "box") if k in entry]
    if len(kinds) != 1:
        raise SceneError(f"{where}: give exactly one of 'mesh', 'grab' or 'box', got {kinds}")
    kind = kinds[0]
    scale = UNIT_SCALE[units]
    if kind == "mesh":
        path = _mesh_path(entry["mesh"], base, where)
        try:
            mesh = load_mesh(path, units=units)
        except MeshError as exc:
            raise SceneError(f"{where}: {exc}") from None
        return mesh, path.stem
    if kind == "grab":
        name = str(entry["grab"])
        if name not in GRAB_OBJECTS:
            close = difflib.get_close_matches(name, GRAB_OBJECTS, n=1, cutoff=0.5)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise SceneError(
                f"{where}: unknown GRAB object '{name[:80]}'; {hint}known: {GRAB_OBJECTS}"
            )
        mesh = load_object(name).copy()  # already metres: not scaled by the file's units
        return validate_mesh(mesh, name=f"GRAB {name}"), name
    size = _vector(entry, "box", where) * scale
    if (size <= 0).any() or size.max() < MIN_EXTENT_M or size.max() > MAX_EXTENT_M:
        raise SceneError(
            f"{where}: box sides must be positive with the largest in "
            f"{MIN_EXTENT_M}-{MAX_EXTENT_M} m, got {short_repr(entry['box'])} {units}"
        )
    return trimesh.creation.box(extents=size), "box"


def _scene_file_parts(data: dict, base: Path, units: str, source: str) -> list[ScenePart]:
    """The parts of the top-level ``scene_file`` (none without one)."""
    if "scene_file" not in data:
        if "up" in data:
            raise SceneError(f"{source}: 'up' is the up axis of a 'scene_file'; give one")
        return []
    up = data.get("up")
    if up is not None and up not in ("y", "z"):
        raise SceneError(f"{source}: 'up' must be y (glTF's convention) or z, got {short_repr(up)}")
    path = _mesh_path(data["scene_file"], base, f"{source}: scene_file")
    try:
        return load_scene_parts(path, units=units, up=up)
    except MeshError as exc:
        raise SceneError(f"{source}: scene_file: {exc}") from None


def _pick_node(
    entry: dict, parts: list[ScenePart], where: str, source: str
) -> tuple[trimesh.Trimesh, str, list[ScenePart]]:
    """The part ``entry["scene_node"]`` names (a node's name, else a mesh's) as the object,
    and the other parts (the obstacles)."""
    _unknown_keys(entry, ENTRY_KEYS, where)
    if not parts:
        raise SceneError(
            f"{where}: 'scene_node' picks a part of a top-level 'scene_file'; give one"
        )
    given = [k for k in ENTRY_KEYS if k != "scene_node" and k in entry]
    if given:
        raise SceneError(
            f"{where}: a scene_node is placed by its file; remove {given} (or give a mesh, "
            "grab or box entry instead)"
        )
    name = entry["scene_node"]
    if not isinstance(name, str):
        raise SceneError(
            f"{where}: 'scene_node' must be a node or mesh name, got {short_repr(name)}"
        )
    picked = [i for i, p in enumerate(parts) if p.node == name]
    picked = picked or [i for i, p in enumerate(parts) if p.mesh_name == name]
    if len(picked) != 1:
        names = sorted({p.node for p in parts})
        close = difflib.get_close_matches(name, names + [p.mesh_name for p in parts], n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        what = "no node or mesh" if not picked else f"{len(picked)} parts"
        raise SceneError(
            f"{where}: {what} named '{name[:80]}' in the scene file; {hint}"
            f"nodes: {names[:40]}{' ...' if len(names) > 40 else ''}"
        )
    i = picked[0]
    return parts[i].mesh, name, parts[:i] + parts[i + 1 :]


def scene_from_dict(data: dict, base: Path | None = None, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from the YAML structure of the module docstring."""
    if not isinstance(data, dict):
        raise SceneError(f"{source}: the top level must be a mapping with 'object'")
    base = Path(base or ".")
    units = data.get("units", "m")
    if not isinstance(units, str) or units not in UNIT_SCALE:
        raise SceneError(
            f"{source}: unknown units {short_repr(units)}; use one of {sorted(UNIT_SCALE)}"
        )
    _unknown_keys(data, TOP_KEYS, source)
    if "object" not in data:
        raise SceneError(f"{source}: 'object' is missing (the mesh to grasp)")
    where = f"{source}: object"
    parts = _scene_file_parts(data, base, units, source)
    entry = data["object"]
    if isinstance(entry, dict) and "scene_node" in entry:
        obj, object_name, parts = _pick_node(entry, parts, where, source)
    else:
        mesh, object_name = _entry_mesh(entry, base, units, where)
        if "position" not in entry:
            raise SceneError(f"{where}: 'position' is missing (where its bounding-box centre goes)")
        obj = _place(mesh, entry, UNIT_SCALE[units], where, center=True)
    obstacles = [part.mesh for part in parts]
    entries = data.get("obstacles") or []
    if not isinstance(entries, list):
        raise SceneError(f"{source}: 'obstacles' must be a list")
    for i, entry in enumerate(entries):
        w = f"{source}: obstacles[{i}]"
        mesh, _ = _entry_mesh(entry, base, units, w)
        obstacles.append(_place(mesh, entry, UNIT_SCALE[units], w, center=False))
    name = data.get("name") or (Path(source).stem if source != "<scene>" else "scene")
    if not isinstance(name, (str, int, float)) or len(str(name)) > 200:
        raise SceneError(f"{source}: 'name' must be a short text, got {short_repr(name)}")
    body = _body_entry(data.get("body"), source)
    hand = data.get("hand")
    if hand is not None and hand not in HANDS:
        raise SceneError(f"{source}: 'hand' must be one of {list(HANDS)}, got {short_repr(hand)}")
    scene = Scene(
        obj,
        obstacles,
        name=str(name),
        source=source,
        object_name=object_name,
        body=body,
        hand=hand,
    )
    return validate_scene(scene, where=source)


def _body_entry(entry, source: str) -> dict[str, float]:
    """A scene's ``body:`` mapping, each value checked as the configuration's ``body.*``."""
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise SceneError(f"{source}: 'body' must be a mapping (age_years, height_m, ...)")
    fields = [f.name for f in dataclasses.fields(BodyConfig)]
    _unknown_keys(entry, tuple(fields), f"{source}: body")
    try:
        return {k: checked_value(f"body.{k}", v, f"{source}: body") for k, v in entry.items()}
    except ConfigError as exc:
        raise SceneError(str(exc)) from None


def validate_scene(scene: Scene, where: str | None = None) -> Scene:
    """Raise :class:`SceneError` for a :class:`Scene` no search can use, whoever built it:
    empty meshes, non-finite vertices, faces indexing missing vertices, coordinates further
    than :data:`MAX_COORD_M` from the origin (``load_scene`` checks all this as it reads;
    scenes built in Python reach the search through here). where: how errors name the scene
    (default: its name)."""
    where = where or scene.name
    named = [("object", scene.object_mesh)]
    named += [(f"obstacles[{i}]", m) for i, m in enumerate(scene.obstacles)]
    for what, mesh in named:
        if not isinstance(mesh, trimesh.Trimesh):
            raise SceneError(f"{where}: {what} is a {type(mesh).__name__}, not a trimesh.Trimesh")
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        if len(v) == 0 or len(f) == 0:
            raise SceneError(f"{where}: {what} has no {'vertices' if len(v) == 0 else 'faces'}")
        if not np.isfinite(v).all():
            raise SceneError(f"{where}: {what} has non-finite vertex coordinates (NaN or inf)")
        if f.min() < 0 or f.max() >= len(v):
            raise SceneError(f"{where}: {what} has faces indexing vertices that do not exist")
        far = float(np.abs(v).max())
        if far > MAX_COORD_M:
            raise SceneError(
                f"{where}: {what} reaches {far:.3g} m from the origin; keep the scene within "
                f"{MAX_COORD_M:g} m of it (move the file's positions, or check its units)"
            )
    return scene


def load_scene(path: str | Path) -> Scene:
    """Read a scene YAML file (see the module docstring)."""
    path = Path(path)
    data = read_yaml_file(path, SceneError, "scene file")
    return scene_from_dict(data, base=path.parent, source=str(path))


def _enclosed(obstacle_sd, center: np.ndarray, rays: int = 256, reach_m: float = 3.0) -> bool:
    """Every ray from ``center`` meets an obstacle within ``reach_m``: marched in 1 cm steps,
    a step within 5 mm of a surface counts as a hit, so no wall is stepped over."""
    dirs = fibonacci_sphere(rays).numpy().astype(np.float64)
    dirs = dirs[dirs[:, 2] > -0.2]  # the floor closes the scene from below anyway
    steps = np.arange(0.02, reach_m, 0.01)
    pts = center + dirs[:, None, :] * steps[None, :, None]
    hit = (obstacle_sd(pts.reshape(-1, 3)).reshape(len(dirs), len(steps)) < 0.005).any(1)
    return bool(hit.all())


def side_room_m(
    obstacle_sd, points: np.ndarray, direction: np.ndarray, reach_m: float = 0.3
) -> float:
    """Free room (m) beside an object on its side facing the horizontal ``direction``: along
    it from the object's surface, marched in 5 mm steps at mid-height, on three lines across
    that side (its centre and halfway to each edge); the median of the three counts (a palm
    covers about half a side, so two of them must be clear: a box turned in a compartment,
    its corners at the walls, has room only towards one end). A line's room counts only where
    an arm can get into it: from a point in it (up to 3 cm from the surface), a straight way
    out clear for an arm's length (:data:`ARM_WAY_M`), upwards or along the side either way
    (a drawer pulled out only part of the way leaves its sides under the closed drawer above,
    boxed in by the drawer's front and back). A step within 5 mm of an obstacle is a hit, so
    no wall is stepped over. ``reach_m`` when nothing is hit.

    obstacle_sd: points (N, 3) -> signed distances (N,) (m, numpy); points: (P, 3) on the
    object's surface, at most ~2 cm apart (metres); direction: (3,) horizontal."""
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    across = np.array([-d[1], d[0], 0.0])
    out, side, z = p @ d, p @ across, p[:, 2]
    low, high = z.min(), z.max()
    middle = np.abs(z - (low + high) / 2) <= (high - low) / 4 + 1e-6
    width = side.max() - side.min()
    steps = np.arange(0.0, reach_m + 1e-9, 0.005)
    rooms = []
    for offset in (-width / 4, 0.0, width / 4):
        line = (side.max() + side.min()) / 2 + offset
        near = middle & (np.abs(side - line) <= 0.015)
        if not near.any():
            rooms.append(0.0)  # no surface there to hold
            continue
        start = d * out[near].max() + across * line  # where the line leaves the surface
        start[2] = (low + high) / 2
        hit = np.flatnonzero(obstacle_sd(start + steps[:, None] * d) < 0.005)
        room = float(steps[hit[0]]) if len(hit) else reach_m
        slot = start + d * min(room / 2, 0.03)
        ways = np.stack([np.array([0.0, 0.0, 1.0]), across, -across])
        along = slot + ARM_STEPS[None, :, None] * ways[:, None, :]  # (3, steps, 3)
        blocked = (obstacle_sd(along.reshape(-1, 3)).reshape(3, -1) < 0.005).any(1)
        rooms.append(0.0 if blocked.all() else room)
    return float(np.median(rooms))


def surface_points(mesh: trimesh.Trimesh, spacing_m: float = 0.01) -> np.ndarray:
    """(P, 3) points on the mesh's surface about ``spacing_m`` apart, and its vertices (seeded:
    the same mesh gives the same points)."""
    count = int(np.clip(mesh.area / spacing_m**2, 100, 20000))
    sampled, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
    return np.concatenate([np.asarray(mesh.vertices), sampled])


def two_hand_room_m(obstacle_sd, points: np.ndarray, directions: int = 8) -> tuple[float, float]:
    """(room (m), heading (rad)) of the pair of opposite horizontal sides with the most room
    for two hands: the smaller room of each pair (:func:`side_room_m`; points (P, 3) on the
    object's surface), over ``directions`` headings in [0, pi); the heading is that of the
    first side, from +x."""
    best = (-1.0, 0.0)
    for a in np.arange(directions) * np.pi / directions:
        d = np.array([np.cos(a), np.sin(a), 0.0])
        room = min(side_room_m(obstacle_sd, points, d), side_room_m(obstacle_sd, points, -d))
        best = max(best, (room, float(a)))
    return best


def needs_two_hands(scene: Scene) -> bool:
    """Whether ``hand: auto`` grasps this object with both hands: too large for one hand
    (:func:`check_object`), or spanning more than :data:`TWO_HAND_SPAN_M` in two directions,
    and within what two hands hold."""
    return object_needs_two_hands(scene.object_mesh.vertices)


def object_needs_two_hands(vertices: np.ndarray) -> bool:
    """:func:`needs_two_hands` for an object's vertices (V, 3) alone (metres)."""
    extents = oriented_extents(vertices)
    fits_two = extents[0] <= MAX_TWO_HAND_WIDTH_M and extents[-1] <= MAX_OBJECT_EXTENT_M
    return fits_two and (extents[0] > MAX_GRIP_WIDTH_M or extents[1] > TWO_HAND_SPAN_M)


def check_object(
    scene: Scene,
    reach_height_m: float | None = MAX_REACH_HEIGHT_M,
    who: str = "a standing adult",
    hands: int = 1,
) -> str | None:
    """Why no human can grasp this object, whatever surrounds it (size, height), or None.
    reach_height_m: the highest lowest point ``who`` reaches (None: no height check); hands:
    1, or 2 for a two-handed grasp (``search.hand=both``), which takes wider objects."""
    obj = scene.object_mesh
    extents = oriented_extents(obj.vertices)
    size = " x ".join(f"{e:.2f}" for e in extents)
    if extents[-1] > MAX_OBJECT_EXTENT_M or (hands == 2 and extents[0] > MAX_TWO_HAND_WIDTH_M):
        return (
            f"the object ({size} m) is larger than {'two hands' if hands == 2 else 'a hand'} can "
            f"hold (smallest side <= {MAX_TWO_HAND_WIDTH_M if hands == 2 else MAX_GRIP_WIDTH_M} "
            f"m, largest <= {MAX_OBJECT_EXTENT_M} m)"
        )
    if hands == 1 and extents[0] > MAX_GRIP_WIDTH_M:
        two = extents[0] <= MAX_TWO_HAND_WIDTH_M
        return (
            f"the object ({size} m) is larger than a hand can hold (smallest side <= "
            f"{MAX_GRIP_WIDTH_M} m, largest <= {MAX_OBJECT_EXTENT_M} m)"
            + ("; two hands can: hand: both (--hand both)" if two else "")
        )
    low, high = obj.bounds[:, 2]
    if high < 0.0:
        return f"the object is below the floor (top at z = {high:.2f} m)"
    if reach_height_m is not None and low > reach_height_m:
        return (
            f"the object is out of reach: its lowest point is {low:.2f} m above the floor "
            f"({who} reaches about {reach_height_m:.2f} m)"
        )
    return None


def check_surroundings(scene: Scene, obstacle_sd, hands: int = 1) -> str | None:
    """Why the obstacles leave no way to the object (inside one, enclosed, no room for two
    hands beside it), or None.

    obstacle_sd: points (N, 3) -> signed distances (N,) to the obstacles (m, numpy); hands: 2
    for a two-handed grasp, which needs :data:`TWO_HAND_ROOM_M` beside two opposite sides."""
    if not scene.obstacles:
        return None
    if (obstacle_sd(np.asarray(scene.object_mesh.vertices)) < 0).mean() > 0.5:
        return "the object lies inside an obstacle (most of its vertices are inside one)"
    if _enclosed(obstacle_sd, scene.object_center):
        return (
            "the object is enclosed by obstacles (a closed container?): every direction "
            "from it is blocked"
        )
    nearest = _nearest_standing_m(obstacle_sd, scene.object_center)
    if nearest > MAX_REACH_DISTANCE_M:
        where = "nowhere" if np.isinf(nearest) else f"{nearest:.2f} m away"
        return (
            f"no floor to stand on within {MAX_REACH_DISTANCE_M} m of the object (horizontally): "
            f"the nearest spot clear of obstacles from the floor to 1.3 m is {where}"
        )
    if hands == 2:
        room, heading = two_hand_room_m(obstacle_sd, surface_points(scene.object_mesh))
        if room < TWO_HAND_ROOM_M:
            return (
                f"no room for two hands beside the object: it has at most {100 * room:.1f} cm "
                f"free on two opposite sides (heading {np.degrees(heading):.0f} deg from +x), and "
                f"a hand needs {100 * TWO_HAND_ROOM_M:.0f} cm; move it away from the walls, or "
                "grasp it with one hand if it fits one (hand: right)"
            )
    return None


def _nearest_standing_m(
    obstacle_sd, center: np.ndarray, clearance_m: float = 0.10, search_m: float = 3.0
) -> float:
    """Horizontal distance (m) from ``center`` to the nearest floor spot where a body's
    column (``clearance_m`` radius, 0.1-1.3 m high) is clear of obstacles; inf if none within
    ``search_m``. Rings 5 cm apart, 72 directions each."""
    radii = np.arange(0.05, search_m + 1e-9, 0.05)
    phi = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    heights = np.array([0.1, 0.5, 0.9, 1.3])
    xy = center[:2] + radii[:, None, None] * np.stack([np.cos(phi), np.sin(phi)], -1)[None]
    pts = np.concatenate(
        [
            np.broadcast_to(xy[:, :, None, :], (*xy.shape[:2], len(heights), 2)),
            np.broadcast_to(heights[None, None, :, None], (*xy.shape[:2], len(heights), 1)),
        ],
        -1,
    )
    clear = (obstacle_sd(pts.reshape(-1, 3)).reshape(pts.shape[:3]) > clearance_m).all(2)
    ring = np.flatnonzero(clear.any(1))
    return float(radii[ring[0]]) if len(ring) else float("inf")


__all__ = [
    "DEMO_SCENE",
    "Scene",
    "SceneError",
    "check_object",
    "check_surroundings",
    "load_scene",
    "needs_two_hands",
    "object_needs_two_hands",
    "scene_from_dict",
    "side_room_m",
    "surface_points",
    "two_hand_room_m",
    "validate_scene",
]

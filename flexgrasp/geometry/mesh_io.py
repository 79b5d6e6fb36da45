"""Mesh loading with validation that names the file and the problem."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from flexgrasp.errors import MeshError

SUPPORTED_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: plausible extent (largest bounding-box side, metres) of anything in a household scene
MIN_EXTENT_M, MAX_EXTENT_M = 0.002, 50.0


def load_mesh(path: str | Path, units: str = "m") -> trimesh.Trimesh:
    """Read a triangle mesh (OBJ, PLY, STL, GLB/GLTF, OFF) and return it in metres.

    Multi-part files (GLB scenes, OBJ groups) are merged into one mesh. Raises
    :class:`MeshError` naming the file and the problem; warns for meshes that are not
    watertight (the signed distance then relies on the winding number, which copes).
    """
    path = Path(path)
    if units not in UNIT_SCALE:
        raise MeshError(f"{path}: unknown units '{units}'; use one of {sorted(UNIT_SCALE)}")
    try:
        return _load_mesh(path, units)
    except OSError as exc:  # a name too long, no permission, a file that vanished
        raise MeshError(f"mesh file {str(path)[:80]!r} cannot be read: {exc.strerror}") from None


def _load_mesh(path: Path, units: str) -> trimesh.Trimesh:
    if not path.exists():
        raise MeshError(f"{path}: file not found")
    if path.is_dir():
        raise MeshError(f"{path}: is a folder, expected a mesh file")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshError(
            f"{path}: unsupported mesh format '{path.suffix}'; "
            f"use one of {', '.join(SUPPORTED_SUFFIXES)}"
        )
    if path.stat().st_size == 0:
        raise MeshError(f"{path}: file is empty")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for broken files
        raise MeshError(
            f"{path}: could not be read as a mesh ({type(exc).__name__}: {exc})"
        ) from exc
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not parts:
            raise MeshError(f"{path}: contains no triangle mesh (only points, lines or nothing)")
        loaded = trimesh.util.concatenate(parts)
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{path}: contains no triangle faces ({type(loaded).__name__})")
    return validate_mesh(loaded, name=str(path), scale=UNIT_SCALE[units], units=units)


#: the rotation that turns a y-up file (glTF's convention) z-up: (x, y, z) -> (x, -z, y)
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
SCENE_SUFFIXES = (".glb", ".gltf", ".obj")


@dataclass(frozen=True)
class ScenePart:
    """One part of a whole-scene file: its node's name, its mesh's name, the mesh (world
    frame, metres, z up)."""

    node: str
    mesh_name: str
    mesh: trimesh.Trimesh


def load_scene_parts(path: str | Path, units: str = "m", up: str | None = None) -> list[ScenePart]:
    """The named parts of a whole-scene file (glTF / GLB nodes, OBJ objects or groups), each
    in the world frame of the file, in metres, z up: ``up`` is the file's up axis, "y"
    (glTF's convention and the default for .glb / .gltf) or "z" (the default otherwise).

    Raises :class:`MeshError` naming the file for anything it cannot use."""
    path = Path(path)
    if units not in UNIT_SCALE:
        raise MeshError(f"{path}: unknown units '{units}'; use one of {sorted(UNIT_SCALE)}")
    up = up or ("y" if path.suffix.lower() in (".glb", ".gltf") else "z")
    if up not in ("y", "z"):
        raise MeshError(f"{path}: up must be 'y' or 'z', got {up!r}")
    try:
        if not path.is_file():
            raise MeshError(f"{path}: scene file not found")
        if path.suffix.lower() not in SCENE_SUFFIXES:
            raise MeshError(f"{path}: a whole scene must be one of {', '.join(SCENE_SUFFIXES)}")
        loaded = trimesh.load(str(path), process=False, force="scene")
    except MeshError:
        raise
    except Exception as exc:  # trimesh raises many types for broken files
        raise MeshError(f"{path}: could not be read ({type(exc).__name__}: {exc})") from None
    rotate = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    parts: list[ScenePart] = []
    open_parts = 0
    for node in loaded.graph.nodes_geometry:
        transform, geometry_name = loaded.graph[node]
        geometry = loaded.geometry.get(geometry_name)
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        v = np.asarray(geometry.vertices, dtype=np.float64)
        v = (v @ transform[:3, :3].T + transform[:3, 3]) @ rotate.T
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            part = validate_mesh(
                trimesh.Trimesh(v, np.asarray(geometry.faces), process=False),
                name=f"{path} part '{node}'",
                scale=UNIT_SCALE[units],
                units=units,
                min_extent_m=0.0,
            )
        open_parts += any("not watertight" in str(w.message) for w in caught)
        for w in caught:
            if "not watertight" not in str(w.message):
                warnings.warn(w.message, stacklevel=2)
        parts.append(ScenePart(str(node), str(geometry_name), part))
    if not parts:
        raise MeshError(f"{path}: contains no triangle mesh")
    if open_parts:
        warnings.warn(
            f"{path}: {open_parts} of {len(parts)} parts are not watertight; inside/outside is "
            "decided by the generalized winding number, which copes with holes",
            stacklevel=2,
        )
    return parts


def validate_mesh(
    mesh: trimesh.Trimesh,
    name: str = "mesh",
    scale: float = 1.0,
    units: str = "m",
    min_extent_m: float = MIN_EXTENT_M,
) -> trimesh.Trimesh:
    """Check and clean a mesh; returns a new mesh scaled by ``scale`` (to metres).
    min_extent_m: the smallest largest side accepted (0 for the parts of a scene: a screw
    of a piece of furniture may be tiny)."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(vertices) == 0:
        raise MeshError(f"{name}: mesh has no vertices (empty)")
    if len(faces) == 0:
        raise MeshError(f"{name}: mesh has no faces (a point cloud?); a triangle mesh is needed")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(
            f"{name}: {int(bad.sum())} vertices have non-finite coordinates (NaN or inf); "
            "fix or re-export the mesh"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{name}: faces index vertices that do not exist (0..{len(vertices) - 1})")
    vertices = vertices * scale
    tri = vertices[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    extent = float(np.ptp(vertices, axis=0).max())
    degenerate = area2 <= (1e-12 * max(extent, 1e-9) ** 2)
    if degenerate.all():
        raise MeshError(f"{name}: all {len(faces)} faces are degenerate (zero area)")
    if degenerate.any():
        warnings.warn(
            f"{name}: dropped {int(degenerate.sum())} degenerate (zero-area) faces of {len(faces)}",
            stacklevel=2,
        )
        faces = faces[~degenerate]
    if not min_extent_m <= extent <= MAX_EXTENT_M:
        raise MeshError(
            f"{name}: largest side is {extent:.4g} m with units '{units}', "
            "which is not the size of a household object or furniture "
            f"({min_extent_m}-{MAX_EXTENT_M} m); "
            "set the right units (m, cm or mm)"
        )
    merged = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    merged.merge_vertices()  # STL and some OBJ exports are triangle soups
    vertices, faces = np.asarray(merged.vertices), np.asarray(merged.faces)
    faces, flipped, parts, watertight = orient_outward(vertices, faces)
    if flipped:
        warnings.warn(
            f"{name}: {flipped} of {parts} parts were inside out (faces wound clockwise seen "
            "from outside); flipped them so that their inside counts as inside",
            stacklevel=2,
        )
    if not watertight:
        warnings.warn(
            f"{name}: mesh is not watertight; inside/outside is decided by the generalized "
            "winding number, which copes with holes",
            stacklevel=2,
        )
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def orient_outward(
    vertices: np.ndarray, faces: np.ndarray, open_share: float = 0.2
) -> tuple[np.ndarray, int, int, bool]:
    """Flip the parts of a mesh that are inside out.

    A part (vertex-connected component) is inside out when its signed volume (divergence
    theorem, about the part's centroid) is negative. That volume is exact for a closed part;
    for an open one (furniture panels, a box without a back) it depends on the missing
    faces, so an open part is flipped only when its volume is below ``-open_share`` times
    its bounding box's: a flat panel (volume ~0) stays as it is.

    vertices (V, 3), faces (F, 3) -> (faces (F, 3), parts flipped, parts, every edge shared
    by exactly two faces). Linear in the faces but for one sort of the edges (~4 s at 2.6M
    faces).
    """
    n = len(vertices)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, first, inverse, counts = np.unique(
        edges[:, 0] * n + edges[:, 1], return_index=True, return_inverse=True, return_counts=True
    )
    unique_edges = edges[first]
    graph = coo_matrix(
        (np.ones(len(unique_edges), np.int8), (unique_edges[:, 0], unique_edges[:, 1])),
        shape=(n, n),
    )
    parts, label = connected_components(graph, directed=False)
    face_part = label[faces[:, 0]]
    is_open = np.zeros(parts, bool)
    is_open[label[unique_edges[counts != 2, 0]]] = True
    size = np.bincount(label, minlength=parts).astype(np.float64)
    centroid = (
        np.stack([np.bincount(label, vertices[:, k], minlength=parts) for k in range(3)], 1)
        / np.maximum(size, 1)[:, None]
    )
    tri = vertices[faces] - centroid[face_part][:, None, :]
    face_volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = np.bincount(face_part, face_volume, minlength=parts)
    order = np.argsort(label, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(label[order]) != 0])
    sorted_v = vertices[order]
    box = np.prod(
        np.maximum.reduceat(sorted_v, starts, axis=0)
        - np.minimum.reduceat(sorted_v, starts, axis=0),
        axis=1,
    )
    flip = (volume < 0) & (~is_open | (volume < -open_share * box))
    if flip.any():
        faces = faces.copy()
        rows = flip[face_part]
        faces[rows] = faces[rows][:, ::-1]
    return faces, int(flip.sum()), int(parts), bool((counts == 2).all())


def oriented_extents(vertices: np.ndarray, max_points: int = 20_000) -> np.ndarray:
    """(3,) sides of a tight oriented bounding box of ``vertices`` (N, 3), smallest first.

    trimesh's minimal box takes a minute on a 2M-face object (its hull has ~650k vertices):
    the box's orientation is found on at most ``max_points`` vertices (seeded draw), the
    extents are then measured on all of them, so the box always holds the whole mesh."""
    v = np.asarray(vertices, dtype=np.float64)
    pick = v
    if len(v) > max_points:
        pick = v[np.random.default_rng(0).choice(len(v), max_points, replace=False)]
    try:
        transform, _ = trimesh.bounds.oriented_bounds(pick)
        local = v @ transform[:3, :3].T
    except Exception:  # degenerate (flat) point sets: the axis-aligned box
        local = v
    return np.sort(np.ptp(local, axis=0))

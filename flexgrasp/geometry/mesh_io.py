"""Mesh loading with validation that names the file and the problem."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh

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


def validate_mesh(
    mesh: trimesh.Trimesh, name: str = "mesh", scale: float = 1.0, units: str = "m"
) -> trimesh.Trimesh:
    """Check and clean a mesh; returns a new mesh scaled by ``scale`` (to metres)."""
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
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise MeshError(
            f"{name}: largest side is {extent:.4g} m with units '{units}', "
            "which is not the size of a household object or furniture "
            f"({MIN_EXTENT_M}-{MAX_EXTENT_M} m); "
            "set the right units (m, cm or mm)"
        )
    out = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    out.merge_vertices()  # STL and some OBJ exports are triangle soups
    if not out.is_watertight:
        warnings.warn(
            f"{name}: mesh is not watertight; inside/outside is decided by the generalized "
            "winding number, which copes with holes",
            stacklevel=2,
        )
    return out

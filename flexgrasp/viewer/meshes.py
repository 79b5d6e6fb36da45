"""A result folder read for display: the samples, the object and the obstacles as meshes,
with each sample's row of ``result.json``; the colours the viewer and the exports share."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from flexgrasp.errors import FlexgraspError
from flexgrasp.result import load_result_arrays


@dataclass
class ResultMeshes:
    """What a result folder holds for display: samples (K, V, 3) best first, their faces,
    the object and obstacle meshes, and each sample's row of result.json."""

    samples: np.ndarray
    faces: np.ndarray
    object_mesh: trimesh.Trimesh
    obstacles: trimesh.Trimesh | None
    rows: list[dict]
    title: str


def load_result_meshes(folder: str | Path) -> ResultMeshes:
    """Read ``result.npz`` and ``result.json`` of a ``flexgrasp grasp`` output folder."""
    folder = Path(folder)
    npz, js = folder / "result.npz", folder / "result.json"
    if not npz.is_file() or not js.is_file():
        raise FlexgraspError(
            f"{folder} is not a flexgrasp result folder (result.npz and result.json are "
            "written by `flexgrasp grasp --out DIR`)"
        )
    info = json.loads(js.read_text())
    arrays = load_result_arrays(folder)
    obstacles = None
    if arrays.get("obstacle_faces") is not None and len(arrays["obstacle_faces"]):
        obstacles = trimesh.Trimesh(
            arrays["obstacle_vertices"], arrays["obstacle_faces"], process=False
        )
    obj = trimesh.Trimesh(arrays["object_vertices"], arrays["object_faces"], process=False)
    samples = arrays.get("vertices", np.zeros((0, 0, 3)))
    return ResultMeshes(
        samples,
        arrays.get("faces", np.zeros((0, 3), int)),
        obj,
        obstacles,
        info.get("samples", []),
        str(info.get("scene", folder.name)),
    )

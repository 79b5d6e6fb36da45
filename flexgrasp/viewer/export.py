"""Mesh exports of a result folder for Blender and game engines: GLB, OBJ, PLY.

flexgrasp works z-up (metres); glTF is y-up by its specification and OBJ by convention
(Blender's OBJ importer reads +Y as up by default). So the GLB's one root node,
``flexgrasp_z_up``, carries the rotation z-up -> y-up (x, y, z) -> (x, z, -y) above the meshes,
which stay in flexgrasp's coordinates (an importer that converts y-up to z-up, as Blender's
does, shows the floor as its floor); OBJ vertices are written rotated, with an MTL file
beside them; PLY stays z-up, with vertex colours (its readers assume no axis).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

from flexgrasp.errors import ConfigError
from flexgrasp.viewer.meshes import load_result_meshes
from flexgrasp.viz.render import OBJECT_RGB, OBSTACLE_RGB, distinct_colors, rgb

#: the formats :func:`export_meshes` writes
EXPORT_FORMATS = ("glb", "ply", "obj")
#: the name of the GLB's root node, which turns flexgrasp's z-up into glTF's y-up
ROOT_NODE = "flexgrasp_z_up"
#: (4, 4) z-up -> y-up: -90 degrees about x, (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])


def export_meshes(folder: str | Path, fmt: str, path: str | Path | None = None) -> Path:
    """The scene, object and samples for Blender and game engines: ``glb`` (one node per
    mesh under a y-up root node, a PBR material each), ``obj`` (one object per mesh, y-up, an
    MTL file of the same name) or ``ply`` (one mesh, z-up, vertex colours). The colours are
    the viewer's."""
    fmt = fmt.lower()
    if fmt not in EXPORT_FORMATS:
        raise ConfigError(f"export format must be glb, ply or obj, got '{fmt}'")
    meshes = load_result_meshes(folder)
    path = Path(path) if path else Path(folder) / f"scene_and_samples.{fmt}"
    parts: list[tuple[str, trimesh.Trimesh, tuple[int, int, int]]] = []
    if meshes.obstacles is not None:
        parts.append(("obstacles", meshes.obstacles, OBSTACLE_RGB))
    parts.append(("object", meshes.object_mesh, OBJECT_RGB))
    colors = distinct_colors(max(len(meshes.samples), 1))
    for k, v in enumerate(meshes.samples):
        parts.append(
            (f"sample_{k:02d}", trimesh.Trimesh(v, meshes.faces, process=False), rgb(colors[k]))
        )
    if fmt == "ply":
        coloured = []
        for _, m, color in parts:
            m = m.copy()
            m.visual = trimesh.visual.ColorVisuals(
                m, vertex_colors=np.tile(np.array([*color, 255], np.uint8), (len(m.vertices), 1))
            )
            coloured.append(m)
        trimesh.util.concatenate(coloured).export(path, file_type="ply")
        return path
    scene = trimesh.Scene()
    scene.graph.update(frame_from=scene.graph.base_frame, frame_to=ROOT_NODE, matrix=Z_UP_TO_Y_UP)
    for name, m, color in parts:
        m = m.copy()
        material = PBRMaterial(
            name=name,
            baseColorFactor=[*color, 255],
            metallicFactor=0.0,
            roughnessFactor=0.8,
            doubleSided=True,  # furniture panels and open meshes show both faces
        )
        m.visual = trimesh.visual.TextureVisuals(material=material)
        scene.add_geometry(m, node_name=name, geom_name=name, parent_node_name=ROOT_NODE)
    if fmt == "obj":  # OBJ has no nodes: the vertices are written with the root's rotation
        scene.export(path, file_type="obj", mtl_name=path.with_suffix(".mtl").name)
    else:
        scene.export(path, file_type=fmt)
    return path

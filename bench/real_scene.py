"""The benches' real-furniture scene: a kitchen wall of three Sweet Home 3D library models
(Debian's sweethome3d-furniture; CC-0 and CC-BY): a sink cabinet, an open bookcase and a
high cabinet side by side, 36,246 triangles, not watertight; a GRAB mug stands on a shelf
of the bookcase (0.78 m), 8 cm behind its front edge. The person reaches in from y < 0.

``subdivide=k`` splits every triangle into 4**k (same shape, 4**k times the faces): the
scaling bench's meshes of 100k-1M faces.
"""

from __future__ import annotations

import numpy as np
import trimesh

from flexgrasp.benchmark.sh3d import catalog_entry, load_furniture
from flexgrasp.benchmark.supports import support_heights
from flexgrasp.data.objects import load_object
from flexgrasp.scene import Scene

BOOKCASE = "Kator Legaz#full-bookcase"
PIECES = ("Blend Swap CC-0#sinkCabinet", BOOKCASE, "Blend Swap CC-0#highCabinet")
SHELF_M = 0.76  # the mug goes on the bookcase support nearest this height


def kitchen_wall(
    subdivide: int = 0, object_name: str = "mug", pieces: tuple[str, ...] = PIECES
) -> Scene:
    """The scene; ``subdivide`` as in the module docstring; ``pieces`` left to right, the
    bookcase (the object's) among them."""
    meshes, x = [], 0.0
    for model_id in pieces:
        entry = catalog_entry(model_id)
        mesh = load_furniture(entry)
        # side by side, backs on the wall y = 0.35, 2 cm apart
        mesh.apply_translation([x + entry.width_m / 2, 0.35 - entry.depth_m / 2, 0.0])
        x += entry.width_m + 0.02
        meshes.append(mesh)
    shelf_mesh = meshes[list(pieces).index(BOOKCASE)]
    lo, hi = shelf_mesh.bounds
    y = lo[1] + 0.08
    centre_x = (lo[0] + hi[0]) / 2
    heights = support_heights(shelf_mesh, np.array([[centre_x, y]]))[0]
    shelf = min(heights, key=lambda h: abs(h - SHELF_M))
    obj = load_object(object_name).copy()
    z = shelf + obj.extents[2] / 2 + 0.001
    obj.apply_translation(np.array([centre_x, y, z]) - obj.bounds.mean(0))
    for _ in range(subdivide):
        meshes = [trimesh.Trimesh(*trimesh.remesh.subdivide(m.vertices, m.faces)) for m in meshes]
    # centre the wall on x = 0 (the object near the middle)
    shift = np.array([-centre_x, 0.0, 0.0])
    for m in (*meshes, obj):
        m.apply_translation(shift)
    return Scene(obj, meshes, name=f"kitchen_wall_{object_name}", object_name=object_name)


def face_count(scene: Scene) -> int:
    return sum(len(m.faces) for m in scene.obstacles)

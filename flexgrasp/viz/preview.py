"""``preview.png`` of a search result: the best samples together in the scene, each of the
best four alone, and a close-up of the best grasp. Offscreen (matplotlib), no GPU.

It takes the scene and the samples' arrays, not a result, so that the result folder
(:mod:`flexgrasp.result`) can write it without this package knowing results."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flexgrasp.scene import Scene
from flexgrasp.viz.render import MeshItem, distinct_colors, draw_meshes

OBJECT_COLOR = (0.95, 0.45, 0.1)
OBSTACLE_COLOR = (0.62, 0.62, 0.6)


def scene_items(scene: Scene, obstacle_alpha: float = 0.35) -> list[MeshItem]:
    items = [
        MeshItem(np.asarray(o.vertices), np.asarray(o.faces), OBSTACLE_COLOR, obstacle_alpha)
        for o in scene.obstacles
    ]
    obj = scene.object_mesh
    items.append(MeshItem(np.asarray(obj.vertices), np.asarray(obj.faces), OBJECT_COLOR))
    return items


def view_azimuth(scene: Scene, pelvis_xy: np.ndarray) -> float:
    """The azimuth (degrees, :func:`~.render.view_rotation`) that looks at the humans from
    their side (90 deg round from behind them, about the object; pelvis_xy (K, 2)). From
    behind, the body hides the hand; from the object's side, the see-through furniture is
    drawn over the body and makes it look inside (raters said so of bodies that stood beside
    it, seen from a fixed angle); at 70 deg most views were still from behind, at 120 deg the
    demo's cupboard stood between the camera and the humans."""
    c = scene.object_center
    d = np.asarray(pelvis_xy).reshape(-1, 2).mean(0) - c[:2]
    # view_rotation's azimuth 0 looks from -y towards +y
    return float(np.degrees(np.arctan2(d[0], -d[1]))) + 90.0


def preview_image(
    scene: Scene,
    vertices: np.ndarray,
    faces: np.ndarray,
    pelvis_xy: np.ndarray,
    labels: list[str],
    path: str | Path,
    together: int = 5,
    alone: int = 4,
) -> Path:
    """Write the preview PNG of K samples, best first: vertices (K, V, 3) and faces (F, 3) of
    the humans, pelvis_xy (K, 2) (where the view comes from), one title per sample."""
    k = len(vertices)
    colors = distinct_colors(max(k, 1))
    az = view_azimuth(scene, pelvis_xy)
    allv = np.concatenate(
        [vertices[: max(together, alone)].reshape(-1, 3), np.asarray(scene.object_mesh.vertices)]
    )
    bounds = (allv.min(0), allv.max(0))
    n_alone = min(alone, k)
    # columns: the overview (two wide), the single samples (two rows), the close-up
    columns = 2 + (n_alone + 1) // 2 + 1
    fig = plt.figure(figsize=(2 * columns, 4), dpi=110)
    grid = fig.add_gridspec(2, columns)
    ax = fig.add_subplot(grid[:, :2])
    items = scene_items(scene) + [
        MeshItem(vertices[i], faces, colors[i]) for i in range(min(together, k))
    ]
    draw_meshes(ax, items, az, 15.0, bounds=bounds)
    ax.set_title(f"{scene.name}: best {min(together, k)} of {k}", fontsize=8)
    for j in range(n_alone):
        a = fig.add_subplot(grid[j % 2, 2 + j // 2])
        items = scene_items(scene) + [MeshItem(vertices[j], faces, colors[j])]
        draw_meshes(a, items, az, 15.0, bounds=bounds)
        a.set_title(labels[j], fontsize=6)
    # close-up of the best grasp: the object and the body's right hand around it
    a = fig.add_subplot(grid[:, -1])
    obj = scene.object_mesh
    c, r = obj.bounds.mean(0), max(float(np.ptp(obj.vertices, 0).max()), 0.08) * 1.2
    near = np.linalg.norm(vertices[0] - c, axis=1) < r
    tri = faces[near[faces].all(1)]
    close = [
        MeshItem(np.asarray(obj.vertices), np.asarray(obj.faces), OBJECT_COLOR),
        MeshItem(vertices[0], tri, colors[0]),
    ]
    draw_meshes(a, close, az, 25.0, floor=False, bounds=(c - r, c + r))
    a.set_title("best grasp, close up", fontsize=7)
    fig.subplots_adjust(left=0.01, right=0.99, top=0.92, bottom=0.01, wspace=0.02, hspace=0.15)
    path = Path(path)
    fig.savefig(path, facecolor="white", format="png")
    plt.close(fig)
    return path

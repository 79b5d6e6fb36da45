"""Offscreen mesh renders with matplotlib only (works headless, no GPU, no display).

A small flat-shaded painter's-algorithm renderer: faces are rotated into a camera frame,
back faces culled, sorted far to near and filled as 2D polygons with Lambert shading. It is
meant for previews and contact sheets (tens of thousands of faces per tile), not for speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402


@dataclass
class MeshItem:
    """vertices (V, 3) metres (z up), faces (F, 3), an RGB colour in [0, 1] and an opacity
    (see-through furniture keeps what is inside it visible)."""

    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[float, float, float] = (0.75, 0.72, 0.68)
    alpha: float = 1.0


def view_rotation(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """World -> camera rotation; the camera looks along camera -z at the scene. azimuth 0 sees
    the front of a body that faces -y; elevation tilts the camera down (degrees)."""
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    # camera axes in world: right, up, backward (towards the viewer)
    back = np.array([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])
    right = np.array([np.cos(a), np.sin(a), 0.0])
    up = np.cross(back, right)
    return np.stack([right, up, back])


def draw_meshes(
    ax,
    items: list[MeshItem],
    azimuth_deg: float = 30.0,
    elevation_deg: float = 15.0,
    floor: bool = True,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Draw meshes on a matplotlib axis (orthographic view)."""
    R = view_rotation(azimuth_deg, elevation_deg)
    light = np.array([0.3, 0.5, 0.8])
    light /= np.linalg.norm(light)
    polys, colors, depths = [], [], []
    for item in items:
        v = np.asarray(item.vertices, dtype=np.float64) @ R.T
        tri = v[np.asarray(item.faces)]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1)
        keep = (n[:, 2] > 0) & (norm > 0)  # facing the camera
        tri, n = tri[keep], n[keep] / norm[keep, None]
        shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
        polys.append(tri[:, :, :2])
        rgb = np.clip(shade[:, None] * np.asarray(item.color)[None], 0, 1)
        colors.append(np.concatenate([rgb, np.full((len(rgb), 1), item.alpha)], 1))
        depths.append(tri[:, :, 2].mean(1))
    if not polys:
        return
    polys, colors, depths = np.concatenate(polys), np.concatenate(colors), np.concatenate(depths)
    order = np.argsort(depths)  # far (small camera z) first
    if bounds is None:
        allv = np.concatenate([np.asarray(i.vertices) for i in items])
        bounds = (allv.min(0), allv.max(0))
    else:
        bounds = (np.asarray(bounds[0]), np.asarray(bounds[1]))
    if floor:
        lo, hi = bounds
        pad = 0.3
        x0, x1, y0, y1 = lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad
        corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
        floor_poly = PolyCollection(
            [(corners @ R.T)[:, :2]], facecolors=[(0.9, 0.9, 0.88)], edgecolors="none", zorder=0
        )
        ax.add_collection(floor_poly)
    ax.add_collection(
        PolyCollection(
            polys[order],
            facecolors=colors[order],
            edgecolors=colors[order],
            linewidths=0.15,
            zorder=1,
        )
    )
    lo, hi = bounds
    box = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    p = box @ R.T
    c, half = (p.min(0) + p.max(0)) / 2, (p.max(0) - p.min(0)).max() / 2 * 1.05
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.axis("off")


#: 8-bit RGB the viewer, the exports and the saved meshes share
OBJECT_RGB = (240, 115, 25)
OBSTACLE_RGB = (165, 165, 160)


def rgb(c) -> tuple[int, int, int]:
    """A colour of floats 0-1 as 8-bit RGB."""
    return tuple(int(round(255 * x)) for x in c)


def distinct_colors(count: int) -> list[tuple[float, float, float]]:
    """``count`` easily told apart RGB colours (matplotlib's tab10, then tab20)."""
    cmap = plt.get_cmap("tab10" if count <= 10 else "tab20")
    return [tuple(float(c) for c in cmap(i % cmap.N)[:3]) for i in range(count)]


def contact_sheet(
    tiles: list[list[MeshItem]],
    path: str | Path,
    columns: int = 8,
    titles: list[str] | None = None,
    tile_px: int = 240,
    azimuth_deg: float | list[float] = 30.0,
    elevation_deg: float = 15.0,
    floor: bool = True,
) -> Path:
    """One tile per list of meshes, written as a PNG grid (``floor``: draw the z = 0 plane);
    ``azimuth_deg``: one view for all tiles, or one per tile."""
    azimuths = azimuth_deg if isinstance(azimuth_deg, list) else [azimuth_deg] * len(tiles)
    rows = int(np.ceil(len(tiles) / columns))
    dpi = 100
    fig, axes = plt.subplots(
        rows,
        columns,
        figsize=(columns * tile_px / dpi, rows * tile_px / dpi),
        dpi=dpi,
        squeeze=False,
    )
    for k, ax in enumerate(axes.ravel()):
        if k < len(tiles):
            draw_meshes(ax, tiles[k], azimuths[k], elevation_deg, floor=floor)
            if titles:
                ax.set_title(titles[k], fontsize=7)
        else:
            ax.axis("off")
    fig.subplots_adjust(left=0.01, right=0.99, top=0.96, bottom=0.01, wspace=0.02, hspace=0.1)
    path = Path(path)
    fig.savefig(path, facecolor="white")
    plt.close(fig)
    return path

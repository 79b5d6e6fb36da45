"""Support surfaces of a furniture mesh, found from its geometry alone: where an object can
be put down, with room above it, and reached from the front.

Vertical lines on a grid over the footprint are crossed with the mesh (every crossing, top
to bottom). A crossing is a support point where its face points up and the next crossing
above is at least the clearance higher: the undersides of boards face down, and a board
with a thin gap above it (a drawer's bottom under the drawer above) has no room. Support
points at one height (within 1 cm) form a mask on the grid; the largest rectangles in that
mask (at least ``min_side_m`` on both sides) are the supports, where the mask keeps only
the cells from which a horizontal path toward -y (the front), above the surface, is clear
of the mesh: shelves behind closed doors and closed compartments are not reachable.

Frame: z up, metres, the front of the furniture toward -y (:func:`load_furniture`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from flexgrasp.benchmark.receptacles import Support

#: crossings closer than this are one crossing (coincident faces of separate parts)
_SAME_CROSSING_M = 1e-4


def vertical_crossings(
    mesh: trimesh.Trimesh, xy: np.ndarray, up_cos: float = 0.9
) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each vertical line ``xy`` (N, 2): (heights (K,) top to bottom, facing up (K,)
    bool), coincident crossings merged (facing up only if none of them faces down). Faces
    are bucketed by x so that each line is crossed with the faces near it only."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    tri = np.asarray(mesh.triangles)
    normals = np.asarray(mesh.face_normals)
    lo, hi = tri[:, :, :2].min(1), tri[:, :, :2].max(1)
    out: list[tuple[np.ndarray, np.ndarray]] = [(np.zeros(0), np.zeros(0, bool))] * len(xy)
    for x in np.unique(xy[:, 0]):
        lines = np.flatnonzero(xy[:, 0] == x)
        near = np.flatnonzero((lo[:, 0] <= x) & (hi[:, 0] >= x))
        if len(near) == 0:
            continue
        a, b, c = tri[near, 0], tri[near, 1], tri[near, 2]
        e1, e2 = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        flat = np.abs(det) > 1e-12  # seen edge-on from above: never crossed
        up = (normals[near, 2] >= up_cos) & (normals[near, 2] > 0)
        p = xy[lines]  # (L, 2)
        d = p[:, None, :] - a[None, :, :2]  # (L, F, 2)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            u = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
            v = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
            hit = flat & (u >= 0) & (v >= 0) & (u + v <= 1)  # NaN (edge-on) compares False
            z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
        hit &= (lo[near, 1] <= p[:, 1:2]) & (hi[near, 1] >= p[:, 1:2])
        for k, line in enumerate(lines):
            zk, upk = z[k, hit[k]], up[hit[k]]
            # top to bottom; at a tie a downward face first: a board's top under the bottom of
            # a part standing on it (a divider) is covered, not a support
            order = np.lexsort((upk, -zk))
            zk, upk = zk[order], upk[order]
            keep = np.r_[True, np.diff(-zk) >= _SAME_CROSSING_M] if len(zk) else np.zeros(0, bool)
            out[line] = (zk[keep], upk[keep])
    return out


def support_heights(
    mesh: trimesh.Trimesh, xy: np.ndarray, clearance_m: float = 0.12, up_cos: float = 0.9
) -> list[list[float]]:
    """Heights (m) of the upward surfaces under each vertical line ``xy`` (N, 2) with at
    least ``clearance_m`` of free space above them, top to bottom."""
    return [
        [float(h) for h, _ in _supports_on_line(z, up, clearance_m)]
        for z, up in vertical_crossings(mesh, xy, up_cos)
    ]


def _supports_on_line(z: np.ndarray, up: np.ndarray, clearance_m: float):
    """(height, room above it) of each support crossing of one line (room inf on top)."""
    above = np.r_[np.inf, z[:-1]] - z
    return [(z[i], above[i]) for i in range(len(z)) if up[i] and above[i] >= clearance_m]


def largest_rectangle(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(row0, row1, col0, col1), ends excluded, of the largest all-True rectangle of a 2-D
    bool mask (the histogram method, O(rows x cols)); None when the mask is empty."""
    rows, cols = mask.shape
    heights = np.zeros(cols, int)
    best, best_area = None, 0
    for r in range(rows):
        heights = np.where(mask[r], heights + 1, 0)
        stack: list[int] = []  # columns of increasing height
        for c in range(cols + 1):
            h = heights[c] if c < cols else 0
            while stack and heights[stack[-1]] >= h:
                top = stack.pop()
                left = stack[-1] + 1 if stack else 0
                area = heights[top] * (c - left)
                if area > best_area:
                    best_area, best = area, (r - heights[top] + 1, r + 1, left, c)
            stack.append(c)
    return best if best_area > 0 else None


def find_supports(
    mesh: trimesh.Trimesh,
    cell_m: float = 0.025,
    min_side_m: float = 0.15,
    min_clearance_m: float = 0.15,
    height_range_m: tuple[float, float] = (0.05, 2.0),
    max_per_level: int = 3,
    reach_check=None,
) -> list[Support]:
    """The support rectangles of ``mesh`` (module docstring), lowest first, each shrunk by
    a cell on every side (an object dropped at its edge would fall off).

    Each :class:`Support` has the rectangle's centre and size (x, y), its height and the
    smallest room above it over the rectangle (at most 1 m). reach_check: points (N, 3) ->
    unsigned distances (N,) to the mesh, for the path to the front (default: a BVH of
    ``mesh``)."""
    (x0, y0, _), (x1, y1, _) = mesh.bounds
    xs = np.arange(x0 + cell_m / 2, x1, cell_m)
    ys = np.arange(y0 + cell_m / 2, y1, cell_m)
    if len(xs) < 2 or len(ys) < 2:
        return []
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    lines = vertical_crossings(mesh, np.stack([gx.ravel(), gy.ravel()], 1))
    points = [_supports_on_line(z, up, min_clearance_m) for z, up in lines]
    all_heights = np.array([h for pts in points for h, _ in pts])
    lo_h, hi_h = height_range_m
    all_heights = all_heights[(all_heights >= lo_h) & (all_heights <= hi_h)]
    if len(all_heights) == 0:
        return []
    if reach_check is None:
        from flexgrasp.geometry.sdf import ExactSDF

        reach_check = ExactSDF([mesh], margin_m=0.0).unsigned_distance
    levels = _levels(all_heights)
    found: list[Support] = []
    for level in levels:
        height = np.full(gx.shape, np.nan)
        room = np.zeros(gx.shape)
        for k, pts in enumerate(points):
            for h, r in pts:
                if abs(h - level) < 0.01:
                    height.flat[k], room.flat[k] = h, min(r, 1.0)
        mask = np.isfinite(height) & _reachable_cells(xs, ys, level, y0, reach_check)
        for _ in range(max_per_level):
            rect = largest_rectangle(mask)
            if rect is None:
                break
            r0, r1, c0, c1 = rect
            mask[r0:r1, c0:c1] = False
            sx, sy = (r1 - r0 - 2) * cell_m, (c1 - c0 - 2) * cell_m
            if min(sx, sy) < min_side_m:
                break  # the largest left is too small: so is every other
            cx, cy = (xs[r0] + xs[r1 - 1]) / 2, (ys[c0] + ys[c1 - 1]) / 2
            h = float(np.nanmedian(height[r0:r1, c0:c1]))
            clearance = float(room[r0:r1, c0:c1].min())
            found.append(Support((float(cx), float(cy)), (float(sx), float(sy)), h, clearance))
    return sorted(found, key=lambda s: s.height)


def _levels(heights: np.ndarray) -> list[float]:
    """Distinct support heights: 1 cm bins, each run of filled bins one level (its median)."""
    bins = np.round(heights / 0.01).astype(int)
    levels, run = [], [bins.min()]
    for b in np.unique(bins)[1:]:
        if b - run[-1] > 1:
            levels.append(run)
            run = []
        run.append(b)
    levels.append(run)
    out = []
    for run in levels:
        sel = heights[(bins >= run[0]) & (bins <= run[-1])]
        out.append(float(np.median(sel)))
    return out


def _reachable_cells(
    xs: np.ndarray, ys: np.ndarray, level: float, front_y: float, unsigned_distance
) -> np.ndarray:
    """(len(xs), len(ys)) bool: a straight path from the cell toward -y, past the
    furniture's front, is clear of the mesh (5 mm) at 4 and 8 cm above the surface (points
    5 mm apart: no panel is stepped over). A door or a closed front blocks every cell behind
    it; a lip lower than 4 cm does not."""
    path_y = np.arange(front_y - 0.05, ys[-1] + 0.005, 0.005)
    zs = level + np.array([0.04, 0.08])
    pts = np.stack(np.broadcast_arrays(xs[:, None, None], path_y[None, :, None], zs), -1)
    free = (unsigned_distance(pts.reshape(-1, 3)) > 0.005).reshape(pts.shape[:3]).all(2)
    # the first blocked point along each column, from the front; cells before it are reached
    blocked = np.where(~free, path_y[None, :], np.inf).min(1)
    return ys[None, :] < blocked[:, None]


__all__ = ["find_supports", "largest_rectangle", "support_heights", "vertical_crossings"]

"""Signed distance to obstacles (negative inside), with the obstacles thickened by a margin.

Two fields over the same definition ``sd(p) = d_mesh(p) * sign(p) - margin``:

- :class:`ExactSDF`: exact closest-point distance with the sign of the generalized winding
  number, so it stays right on non-watertight, multi-part and thin-walled furniture. Its
  bounding-volume hierarchy is built once (Warp, :class:`~.warp_kernels.MeshBVH`; libigl,
  which rebuilds its trees on every call, where Warp is not usable). Used by the metrics;
  differentiable through a custom autograd function (the gradient of a distance field is
  the unit vector from the closest point).
- :class:`SDFGrid`: a field sampled once on a voxel grid and read with trilinear
  interpolation (a fused Warp kernel on the CPU): differentiable and fast, for the
  optimizer. ``from_exact`` samples an :class:`ExactSDF` (obstacles) coarse-to-fine: a coarse
  grid everywhere, exact values on the fine grid only in the narrow band where the coarse
  interpolation cannot decide the sign; the winding number is computed at a few samples
  and carried to the others across the triangles between (:meth:`ExactSDF.inside_across`).
  ``from_points`` samples the distance to a dense point
  set of a small object (the grasp prior's object code).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import edt
import igl
import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from scipy.ndimage import distance_transform_edt, find_objects, label
from scipy.spatial import cKDTree

from flexgrasp.geometry.warp_kernels import (
    CROSSING_UNSURE,
    MeshBVH,
    mesh_bvh,
    scale_rows,
    trilinear_value_grad,
)


def _merge(meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(meshes, trimesh.Trimesh):
        meshes = [meshes]
    if len(meshes) == 0:
        raise ValueError("no obstacle meshes given")
    merged = trimesh.util.concatenate(list(meshes)) if len(meshes) > 1 else meshes[0]
    v = np.ascontiguousarray(merged.vertices, dtype=np.float64)
    f = np.ascontiguousarray(merged.faces, dtype=np.int64)
    return v, f


def _sign_check_points(meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> np.ndarray | None:
    """Points on both sides of a single closed, consistently wound mesh's surface (0.5 to
    20 mm along the normals of 1,024 seeded surface samples, where a hand's vertices come)
    and 512 in its box; None for any other mesh (several, open, inconsistently wound or of
    several bodies). Inner faces or parts through each other (a teapot's lid) mislead the
    pseudo-normal up to 2 cm out at ~0.2 % of such points: 8,700 of them catch that."""
    if not isinstance(meshes, trimesh.Trimesh):
        if len(meshes) != 1:
            return None
        meshes = meshes[0]
    m: trimesh.Trimesh = meshes
    if len(m.faces) == 0 or not (m.is_watertight and m.is_winding_consistent) or m.body_count != 1:
        return None
    on, face = trimesh.sample.sample_surface(m, 1024, seed=0)
    normal = m.face_normals[face]
    offsets = [-0.01, -0.003, -0.0005, 0.0005, 0.003, 0.005, 0.01, 0.02]
    around = np.concatenate([on + k * normal for k in offsets])
    box = np.random.default_rng(0).uniform(*m.bounds, (512, 3))
    return np.concatenate([around, box])


#: how far (m) :attr:`SDFGrid.refine_band_m` reaches past the most that a sheet's slab reads
_SHEET_SLACK_M = 0.001
#: interpolated gradients shorter than this mark where the lattice flattens over a sheet that
#: its samples straddle (the field's own gradient has length 1): along the sheet's normal
#: |v - 2a| / v, under 0.5 wherever its slab reads above ``refine_m`` (voxels up to 2 cm);
#: tilted sheets and the slab's edges asked for 0.8 (0.7 lost 1 % of a slab at 2.5 cm)
_FLAT_GRADIENT = 0.8

#: distances (m) below which :meth:`ExactSDF.inside_at` takes a point to be on the surface:
#: far above the float32 error of a closest point a few metres from the origin (~1e-7 m)
_ON_SURFACE_M = 1e-6
#: :meth:`ExactSDF.inside_across` carries a winding number along a segment of length L only
#: max(this, 0.75 L) metres from every rim: at distance r, the segment turns the winding
#: number by at most atan(L / 2r) / pi around a straight rim (0.19 at 0.75 L, 0.18 for the
#: 2.6 cm of a 1.5 cm lattice cell's diagonal at 2 cm), less than :data:`_WINDING_MARGIN`
_RIM_CLEARANCE_M = 0.02
#: ... and only where the carried winding number is this far from 1/2
_WINDING_MARGIN = 0.25
#: the spacing (metres) of the points along the rims that stand for them
_RIM_SPACING_M = 0.004


class ExactSDF:
    """Exact signed distance to the union of meshes, thickened by ``margin_m``.

    Accepts numpy points (``query``) or torch points (``__call__``, differentiable).
    """

    def __init__(
        self,
        meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh],
        margin_m: float = 0.005,
        sign: str = "winding",
    ):
        """sign: ``"winding"`` (the generalized winding number, robust to holes, several
        parts and self-intersections) or ``"auto"``: where the meshes are one closed,
        consistently wound body and its pseudo-normal agrees with the winding number on
        points around its surface, the side comes from the closest point's pseudo-normal
        (~5x cheaper a query; a grasped object, not furniture)."""
        if sign not in ("winding", "auto"):
            raise ValueError(f"sign must be 'winding' or 'auto', not {sign!r}")
        self.vertices, self.faces = _merge(meshes)
        self.margin_m = float(margin_m)
        self._bvh: MeshBVH | None | bool = False  # False: not built yet
        #: points around the surface on which the two signs must agree (None: winding only)
        self._sign_check = _sign_check_points(meshes) if sign == "auto" else None
        self.normal_sign = False

    @classmethod
    def from_arrays(cls, vertices: np.ndarray, faces: np.ndarray, margin_m: float = 0.0):
        """From vertices (V, 3) and faces (F, 3) without building a trimesh."""
        sdf = cls.__new__(cls)
        sdf.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        sdf.faces = np.ascontiguousarray(faces, dtype=np.int64)
        sdf.margin_m = float(margin_m)
        sdf._bvh = False
        sdf._sign_check, sdf.normal_sign = None, False
        return sdf

    def __getstate__(self) -> dict:  # the Warp mesh does not pickle; it is rebuilt on use
        return {**self.__dict__, "_bvh": False, "_rims": None}  # the rims too (not sent)

    @property
    def bvh(self) -> MeshBVH | None:
        """The mesh's prebuilt hierarchy (None: libigl answers the queries)."""
        if self._bvh is False:
            self._bvh = mesh_bvh(self.vertices, self.faces)
            check = self._sign_check
            if self._bvh is not None and check is not None:
                winding = self._bvh.query(check)[1]
                self.normal_sign = bool(np.array_equal(winding, self._bvh.query(check, True)[1]))
        return self._bvh

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the obstacles (metres)."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """(N,) generalized winding number: ~1 inside, ~0 outside, fractional near holes."""
        q = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return igl.fast_winding_number(self.vertices, self.faces, q)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) -> (signed distance (N,) metres, closest surface points (N, 3))."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        sd, closest = np.full(len(p), np.nan), np.full((len(p), 3), np.nan)
        # a non-finite point has no distance (and would crash libigl's tree walk)
        ok = np.flatnonzero(np.isfinite(p).all(1))
        if len(ok) == 0:
            return sd, closest
        q = p[ok] if len(ok) < len(p) else p
        if self.bvh is not None:
            dist, inside, near = self.bvh.query(q, normal_sign=self.normal_sign)
        else:
            # exact unsigned distance; sign from the generalized winding number (> 0.5
            # inside), robust to holes (igl's combined fast-winding mode loses ~1e-5 m)
            dist, near = self._igl_closest(q)
            inside = self.winding_number(q) > 0.5
        sd[ok] = np.where(inside, -dist, dist) - self.margin_m
        closest[ok] = near
        return sd, closest

    def inside_at(self, points: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """(N,) bool: where :meth:`query` puts points (N, 3) finite inside (its signed distance
        plus the margin below 0), given their distances ``dist`` (N,) to the surface itself
        (:meth:`unsigned_distance`). The side alone, without the closest points that
        :meth:`query` finds again (the winding number is most of a query's cost, but not all)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if self.bvh is None or self.normal_sign:
            return self.query(p)[0] + self.margin_m < 0
        # on the surface, query's own closest point decides (its (-d - m) + m < 0 is false
        # where its d is 0, and the two kernels' d may differ there by a float32 step);
        # elsewhere its side is the winding number's
        on = np.asarray(dist) <= _ON_SURFACE_M
        off = self.bvh.inside(p[~on])
        if off is None:  # this Warp has no winding number alone
            return self.query(p)[0] + self.margin_m < 0
        out = np.empty(len(p), dtype=bool)
        out[~on] = off
        if on.any():
            out[on] = self.query(p[on])[0] + self.margin_m < 0
        return out

    def inside_across(
        self, points: np.ndarray, dist: np.ndarray, anchors: np.ndarray, anchor_of: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: :meth:`inside_at` for points (N, 3) at distances ``dist`` (N,), each near
        one of ``anchors`` (M, 3) (``anchor_of`` (N,) int): the winding number at the anchor
        plus the signed count of the triangles that the segment from it to the point crosses.

        The generalized winding number jumps by exactly 1 across a triangle and is smooth
        elsewhere; it varies fast only around the rims of holes (an open edge: turning once
        around one takes it through a whole unit). So the count decides where the segment
        keeps clear of every rim (:data:`_RIM_CLEARANCE_M`) and the sum is not within
        :data:`_WINDING_MARGIN` of 1/2; elsewhere (and where the count is not sure: the
        segment touches an edge, a vertex or a triangle's plane; and on the surface) the
        point gets its own winding number. One winding number an anchor rather than one a
        point: a crossing count costs ~1/100 of a winding number."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        dist = np.asarray(dist)
        bvh = self.bvh
        if bvh is None or self.normal_sign or not len(p):
            return self.inside_at(p, dist)
        used, slot = np.unique(anchor_of, return_inverse=True)
        winding = bvh.winding(anchors[used])
        starts = anchors[used][slot]
        count = bvh.crossings(starts, p) if winding is not None else None
        if count is None:  # this Warp has neither kernel
            return self.inside_at(p, dist)
        total = winding[slot] + count
        length = np.linalg.norm(p - starts, axis=1)
        own = (count == CROSSING_UNSURE) | (dist <= _ON_SURFACE_M)
        # an anchor's own number needs no margin
        own |= (np.abs(total - 0.5) < _WINDING_MARGIN) & (length > 0)
        rims, spacing = self.rims
        ask = np.flatnonzero(~own & (length > 0))
        if rims is not None and len(ask):
            # the segment's distance to the rims, at least: its midpoint's, less its half
            # length and half the rims' sample spacing
            half = 0.5 * length[ask]
            clear = np.maximum(_RIM_CLEARANCE_M, 1.5 * half) + half + 0.5 * spacing
            mid = 0.5 * (p[ask] + starts[ask])
            near = rims.query(mid, distance_upper_bound=float(clear.max()), workers=-1)[0]
            own[ask[near < clear]] = True
        out = total > 0.5
        if own.any():
            out[own] = self.inside_at(p[own], dist[own])
        return out

    @property
    def rims(self) -> tuple[cKDTree | None, float]:
        """(a tree of points every few millimetres along the meshes' rims, their spacing in
        metres): the edges where the surface ends (None: no rim, closed meshes), found with
        the vertices merged by position (furniture often repeats a vertex per face)."""
        if getattr(self, "_rims", None) is None:
            self._rims = _rim_samples(self.vertices, self.faces, _RIM_SPACING_M)
        return self._rims

    def unsigned_distance(self, points: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """points (N, 3) finite -> distance (N,) to the surface itself (no margin, no sign).
        ``bound`` (N,): distances (m) known to hold (the search starts from them: the same
        distances, found faster)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if self.bvh is not None:
            return self.bvh.distance(p, bound).astype(np.float64)
        return self._igl_closest(p)[0]

    def _igl_closest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """libigl (rebuilding its tree): unsigned distances (N,) and closest points (N, 3)."""
        dist, _, near, _ = igl.signed_distance(
            p, self.vertices, self.faces, sign_type=igl.SIGNED_DISTANCE_TYPE_UNSIGNED
        )
        return dist, near

    def value_and_grad(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) -> (signed distance (N,), gradient (N, 3)): the gradient of a distance
        field is the unit vector from the closest surface point, flipped inside."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        sd, closest = self.query(p)
        diff = p - closest
        norm = np.linalg.norm(diff, axis=1, keepdims=True)
        sign = np.where(sd + self.margin_m < 0, -1.0, 1.0)[:, None]
        return sd, sign * diff / np.maximum(norm, 1e-12)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., 3) -> signed distance (...), differentiable w.r.t. points."""
        return _ExactSDFFunction.apply(points, self)


class _ExactSDFFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points, sdf: ExactSDF):
        sd, grad = sdf.value_and_grad(points.detach().reshape(-1, 3).cpu().numpy())
        ctx.save_for_backward(torch.as_tensor(grad, dtype=points.dtype, device=points.device))
        return torch.as_tensor(sd, dtype=points.dtype, device=points.device).reshape(
            points.shape[:-1]
        )

    @staticmethod
    def backward(ctx, grad_out):
        (grad,) = ctx.saved_tensors
        return (grad_out.reshape(-1, 1) * grad).reshape(*grad_out.shape, 3), None


class SDFGrid(torch.nn.Module):
    """Signed distance sampled on a regular grid, read by trilinear interpolation.

    values: (D, H, W) = (nz, ny, nx) metres; origin: (3,) position of sample [0, 0, 0];
    voxel: spacing (metres). Outside the grid the value at the nearest grid point plus the
    distance to the grid is returned (the grid is padded, so that is outside the obstacles).

    exact, refine_m: where the interpolated value is within ``refine_m`` of zero, the exact
    field decides (value and gradient). Interpolation errs by a millimetre or two at concave
    corners and edges of thin panels, so this keeps the sign right near the surface at the
    cost of exact queries for the few points that are that close. The band is widened where
    the voxel is coarse enough to hide a sheet (:attr:`refine_band_m`).
    """

    def __init__(
        self,
        values: torch.Tensor,
        origin: np.ndarray,
        voxel: float,
        exact: ExactSDF | None = None,
        refine_m: float = 0.0025,
    ):
        super().__init__()
        self.exact = exact
        self.refine_m = float(refine_m)
        self.register_buffer("values", values.float()[None, None])  # (1, 1, D, H, W)
        self.register_buffer("origin", torch.as_tensor(origin, dtype=torch.float32))
        self.voxel = float(voxel)

    @classmethod
    def from_exact(
        cls,
        sdf: ExactSDF,
        voxel_m: float = 0.01,
        padding_m: float = 0.10,
        bounds: np.ndarray | None = None,
        max_voxels: int = 24_000_000,
        coarse_factor: int = 3,
    ) -> SDFGrid:
        """Sample ``sdf`` on a grid over ``bounds`` ((2, 3), default: obstacle bounds) padded by
        ``padding_m``. The voxel grows (with a warning) if the grid would exceed ``max_voxels``."""
        lo, hi = sdf.bounds if bounds is None else np.asarray(bounds, dtype=np.float64)
        lo, hi = lo - padding_m, hi + padding_m
        size = hi - lo
        voxel = float(voxel_m)
        count = np.prod(np.ceil(size / voxel) + 1)
        if count > max_voxels:
            voxel = float((np.prod(size) / max_voxels) ** (1 / 3)) * 1.01
            warnings.warn(
                f"signed-distance grid over {size.round(2).tolist()} m would need {int(count):,} "
                f"voxels at {voxel_m * 100:.1f} cm; using {voxel * 100:.2f} cm voxels "
                "(thin walls may be missed: reduce the scene or raise geometry.sdf_max_voxels)",
                stacklevel=2,
            )
        n = np.ceil(size / voxel).astype(int) + 1
        # coarse grid with exact values everywhere
        cn = np.ceil((n - 1) / coarse_factor).astype(int) + 1
        coarse_axes = [lo[i] + np.arange(cn[i]) * voxel * coarse_factor for i in range(3)]
        cz, cy, cx = np.meshgrid(coarse_axes[2], coarse_axes[1], coarse_axes[0], indexing="ij")
        coarse_pts = np.stack([cx, cy, cz], -1).reshape(-1, 3)
        coarse = _lattice_values(sdf, coarse_pts, cz.shape)
        # upsampled, for the samples far from every surface
        fine = F.interpolate(
            torch.from_numpy(coarse).float()[None, None],
            size=tuple(int(s) for s in ((cn - 1) * coarse_factor + 1)[::-1]),
            mode="trilinear",
            align_corners=True,
        )[0, 0][: n[2], : n[1], : n[0]].numpy()
        # the narrow band made exact: every fine sample within 3 fine voxels of the surface
        # (all that the interpolation near it reads). The field is 1-Lipschitz, so a sample p
        # is at least |sd(q)| - |p - q| from the surface, q its nearest coarse sample.
        flat, q_flat, gap = _band_samples(coarse, n, coarse_factor, voxel, 3.0 * voxel)
        idx = np.unravel_index(flat, fine.shape)
        pts = np.stack([lo[0] + idx[2] * voxel, lo[1] + idx[1] * voxel, lo[2] + idx[0] * voxel], -1)
        fine = fine.astype(np.float32)
        q_sd = coarse.reshape(-1)[q_flat]
        fine[idx] = _band_values(sdf, pts, q_sd, gap, (q_flat, coarse_pts))
        return cls(torch.from_numpy(fine), lo, voxel, exact=sdf)

    def fill_enclosed(
        self,
        keep_points: np.ndarray,
        floor_z: float = 0.0,
        max_volume_m3: float = 2.0,
    ) -> float:
        """Make the free pockets that obstacles enclose solid; returns their volume (m^3).

        Furniture from libraries is often built of separate thin panels: a closed cabinet is
        six slabs around an empty box, so a leg pushed through its front costs only the
        vertices inside the 2 cm panel, and a body may stand inside it. A free voxel that
        cannot reach the grid's sides or top through free voxels, with the floor
        (z <= ``floor_z``) closed, is such a pocket (gaps narrower than a voxel seal it,
        as they would for a limb); it gets the negative distance to the free space outside,
        so the field pushes a limb back out the way it came. Left free: pockets holding one of
        ``keep_points`` (N, 3) (the object, wherever it is) and pockets larger than
        ``max_volume_m3`` (a closed room is a place to stand, not a cabinet). Values near the
        panels' outer faces are untouched, so the surfaces the search touches keep their
        exact distances."""
        vals = self.values[0, 0]
        nz, ny, nx = vals.shape
        z = self.origin[2].item() + self.voxel * np.arange(nz)
        free = (vals > 0).cpu().numpy()
        free[z <= floor_z] = False
        labels, count = label(free)  # 6-connected
        if count <= 1:
            return 0.0
        outside = np.zeros(count + 1, dtype=bool)
        for face in (labels[-1], labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1]):
            outside[np.unique(face)] = True
        keep = np.asarray(keep_points, dtype=np.float64).reshape(-1, 3)
        ijk = np.rint((keep - self.origin.cpu().numpy()) / self.voxel).astype(np.int64)
        inside_grid = np.all((ijk >= 0) & (ijk < [nx, ny, nz]), axis=1)
        outside[labels[ijk[inside_grid, 2], ijk[inside_grid, 1], ijk[inside_grid, 0]]] = True
        sizes = np.bincount(labels.reshape(-1), minlength=count + 1) * self.voxel**3
        outside |= sizes > max_volume_m3
        outside[0] = True  # label 0: obstacle (and floor) voxels
        pocket = ~outside[labels]
        if not pocket.any():
            return 0.0
        # depth below the free space outside: a distance transform over the pockets' box
        idx = np.nonzero(pocket)
        lo = np.maximum(np.min(idx, axis=1) - 8, 0)
        hi = np.minimum(np.max(idx, axis=1) + 9, [nz, ny, nx])
        box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        solid = ~free[box] | pocket[box]
        solid[z[box[0]] <= floor_z] = True  # below the floor counts as solid here too
        depth = _distance_transform(solid) * self.voxel
        sub = vals[box]
        sub[torch.from_numpy(pocket[box])] = -torch.from_numpy(
            np.maximum(depth[pocket[box]] - 0.5 * self.voxel, 0.5 * self.voxel)
        ).to(vals)
        return float(pocket.sum() * self.voxel**3)

    def solid_floor(
        self,
        floor_z: float = 0.0,
        max_height_m: float = 0.6,
        max_box_voxels: int = 2_000_000,
    ) -> int:
        """Deepen the field inside obstacles standing on the floor, as if the floor under
        them were part of them; returns how many voxels changed.

        Inside a fridge's base or a cabinet's plinth the exact depth is the distance to the
        nearest face, and within a few centimetres of the floor that is the bottom face: the
        gradient points down, the floor contact (the lowest vertex on the floor) lifts the
        body straight back, and a foot stepped into the base stays there (the worst kept
        two-handed humans had 800-1,000 foot vertices 3-5 cm deep in a fridge's 10 cm base).
        The floor is solid, so the bottom face is no way out: inside voxels up to
        ``max_height_m`` above the floor get the depth to the free space with the floor
        closed (a distance transform over each solid part that touches the floor), wherever
        that is deeper than their own value by more than a voxel; the field there then
        points to the base's front or sides. Values outside the obstacles are untouched.
        A part whose box exceeds ``max_box_voxels`` (a room's joined walls) is left as it
        is: thin walls, whose sides are nearer than the floor but for their lowest
        centimetres. A floor mesh among the obstacles (within the margin of ``floor_z``)
        counts as the floor."""
        vals = self.values[0, 0]
        voxel = self.voxel
        margin = self.exact.margin_m if self.exact is not None else 0.0
        z = self.origin[2].item() + voxel * np.arange(vals.shape[0])
        below = z <= floor_z + margin
        top = int(np.searchsorted(z, floor_z + max_height_m, side="right"))
        if not below.any() or below[:top].all():
            return 0
        first = int(np.argmax(~below))  # the lowest layer above the floor
        band = (vals[:top] < 0).cpu().numpy()  # the solid of the low band
        low = band.copy()
        low[below[:top]] = False
        labels, _ = label(low)  # 6-connected solid parts
        boxes = find_objects(labels)
        standing = np.unique(labels[first])
        changed = 0
        for part in standing[standing > 0]:
            found = boxes[part - 1]
            lo = np.maximum([b.start - 2 for b in found], 0)
            hi = np.minimum([b.stop + 2 for b in found], low.shape)
            if np.prod(hi - lo) > max_box_voxels:
                continue
            box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
            solid = band[box].copy()
            solid[below[:top][box[0]]] = True
            depth = _distance_transform(solid) * voxel
            # sure only where every voxel beyond the box (above it, beside it) is further
            # away than the free voxel found inside it; below the box is floor, solid
            k = np.ix_(*[np.arange(a, b) for a, b in zip(lo, hi, strict=True)])
            room = np.full(solid.shape, np.inf)
            for axis, (ka, a, b, n) in enumerate(zip(k, lo, hi, vals.shape, strict=True)):
                if b < n:
                    room = np.minimum(room, b - ka)
                if a > 0 and axis > 0:
                    room = np.minimum(room, ka - a + 1)
            sub = vals[:top][box]  # a view: written in place
            deeper = -(depth - 0.5 * voxel)
            change = (labels[box] == part) & (depth <= room * voxel)
            change &= deeper < sub.cpu().numpy() - voxel
            if change.any():
                sub[torch.from_numpy(change)] = torch.from_numpy(deeper[change]).to(vals)
                changed += int(change.sum())
        return changed

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        half_m: float,
        voxel_m: float,
        inside: tuple[np.ndarray, np.ndarray] | None = None,
        exact_within_m: float = 0.03,
    ) -> SDFGrid:
        """Distance to the nearest of ``points`` (N, 3) on the cube lattice [-half, half]^3
        (one lattice point every ``voxel_m``), negative inside the mesh ``inside`` (vertices,
        faces) by its winding number; no exact field, so no refinement.

        For a small object, densely sampled: a Euclidean distance transform of the voxelized
        points everywhere (fast), exact nearest-point distances within ``exact_within_m`` of
        them (where a grasp is decided)."""
        pts = np.asarray(points, dtype=np.float64)
        half = float(half_m)
        n = int(np.ceil(2 * half / voxel_m)) + 1
        axis = -half + voxel_m * np.arange(n)

        def lattice(flat: np.ndarray) -> np.ndarray:  # flat (z, y, x) indices -> (N, 3)
            z, rest = np.divmod(flat, n * n)
            y, x = np.divmod(rest, n)
            return np.stack([axis[x], axis[y], axis[z]], -1)

        occupied = np.ones((n, n, n), dtype=bool)
        ijk = np.clip(np.round((pts + half) / voxel_m).astype(int), 0, n - 1)
        occupied[ijk[:, 2], ijk[:, 1], ijk[:, 0]] = False
        dist = (_distance_transform(occupied) * voxel_m).reshape(-1)
        near = np.flatnonzero(dist < exact_within_m)
        dist[near], _ = cKDTree(pts).query(lattice(near))
        if inside is not None:
            v, f = np.asarray(inside[0], dtype=np.float64), np.asarray(inside[1], dtype=np.int64)
            # only lattice points inside the bounding box can be inside the mesh
            iz, iy, ix = (
                np.flatnonzero((axis >= v[:, k].min()) & (axis <= v[:, k].max())) for k in (2, 1, 0)
            )
            box = ((iz[:, None, None] * n + iy[None, :, None]) * n + ix[None, None, :]).reshape(-1)
            q = lattice(box)
            # Warp's winding number where it can (the same sides as libigl's on the lattices
            # of all 52 GRAB objects, in about half the time), else libigl's
            bvh = mesh_bvh(v, f)
            solid = None if bvh is None else bvh.inside(q)
            if solid is None:
                solid = igl.fast_winding_number(v, f, q) > 0.5
            dist[box[solid]] *= -1
        values = torch.tensor(dist.reshape(n, n, n), dtype=torch.float32)
        origin = torch.full((3,), -half, dtype=torch.float32).numpy()
        return cls(values, origin, voxel_m)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., 3) metres -> signed distance (...), differentiable w.r.t. points."""
        return _TrilinearSDF.apply(points, self)

    @property
    def refine_band_m(self) -> float:
        """How near zero (m) an interpolated value is read from the exact field where the
        lattice flattens (its interpolated gradient shorter than ``_FLAT_GRADIENT``);
        elsewhere ``refine_m`` decides (0: no exact reads).

        Furniture from libraries is full of sheets of no thickness (the benches' kitchen wall:
        168 standing free, up to 72 cm across), solid only by the margin m, a slab 2m thick.
        Crossing a cell a from the nearest sample (voxel v), a sheet reads 2a - 2a^2 / v - m
        by interpolation, v / 2 - m mid-cell, where both neighbouring samples lie outside its
        slab: at the fast preset's 1.5 cm and 5 mm that is 2.5 mm, the default band itself,
        and at about a tenth of the offsets within a cell the sheet vanished from the field
        (up to 86 % of its slab read outside). The slab reads at most a little more (3.3 mm
        at 1.5 cm; an axis-aligned sheet is the worst), so v / 2 - m + 1 mm finds all of it
        (sheets flat and tilted at 1-2.5 cm: tests/test_sdf.py). Over such a slab the lattice
        flattens, the interpolated gradient |v - 2a| / v long along the sheet's normal where
        the field's own is 1, so only there is the band wider: everywhere, it had moved the
        fast preset's hands 2.85 -> 3.24 mm from their grasps on the benchmark's boxes, which
        have no sheets. At 1 cm voxels and the default margin it is ``refine_m`` itself."""
        if self.refine_m <= 0 or self.exact is None:
            return self.refine_m
        return max(self.refine_m, self.voxel / 2 - self.exact.margin_m + _SHEET_SLACK_M)

    def value_and_grad(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Without autograd: (N,) values and (N, 3) gradients."""
        p = points.detach().reshape(-1, 3)
        fused = trilinear_value_grad(self.values[0, 0], self.origin, self.voxel, p)
        value, grad = _trilinear(self, p) if fused is None else fused
        if self.exact is not None and self.refine_m > 0:
            size, band = value.abs(), self.refine_band_m
            close = size < self.refine_m
            if band > self.refine_m:  # and where the lattice flattens: a sheet mid-cell
                close |= (size < band) & (grad.square().sum(-1) < _FLAT_GRADIENT**2)
            near = torch.nonzero(close).squeeze(1)
            if len(near):
                sd, g = self._exact_near(p[near])
                value[near] = torch.as_tensor(sd, dtype=value.dtype, device=value.device)
                grad[near] = torch.as_tensor(g, dtype=grad.dtype, device=grad.device)
        return value, grad

    def _exact_near(self, points: torch.Tensor):
        """Exact values and gradients at points (N, 3) near the surface.

        The closest point gives the distance; the side (inside or outside) costs ~14x more
        by the winding number, yet the lattice already knows it: its samples near surfaces
        hold exact distances, so where a corner q of the point's cell has |p - q| < d(p) +
        d(q), the two free balls meet and no surface lies between p and q: p is on q's side.
        That decides ~99 % of the points (real furniture, 500 bodies: 4 against 38 ms); the
        rest take the winding number. Near the holes of a non-watertight mesh, where the
        winding number crosses 1/2 in free space, ~1.5 % of these points get the side of
        their corner rather than their own winding number's, as the lattice's samples
        there did (:func:`_band_values`)."""
        bvh = self.exact.bvh if points.device.type == "cpu" else None
        if bvh is None:
            return self.exact.value_and_grad(points.cpu().numpy())
        # where the raw surface should be, by the lattice's reading of the thickened one (within
        # refine_band_m) and its error (about a cell's diagonal): it bounds the closest-point
        # search, which returns the same face whatever the bound (a point with no face that
        # close is searched again without it)
        within = self.refine_band_m + self.exact.margin_m + self.voxel * 3**0.5
        value, grad, _ = bvh.signed_distance_near_grid(
            points, self.values[0, 0], self.origin, self.voxel, self.exact.margin_m, within
        )
        return value, grad


def _distance_transform(mask: np.ndarray) -> np.ndarray:
    """(D, H, W) bool -> float64 (D, H, W): each True voxel's Euclidean distance (voxels) to
    the nearest False one, as scipy's ``distance_transform_edt`` gives it, bit for bit: the
    squared distances are integers, exact in the ``edt`` package's float32 (below 2^24), and
    their square roots are taken here in float64. ``edt`` runs on torch's threads and took a
    seventh to a third of scipy's time (the bench's wall: 0.3 s of scipy's per fill)."""
    if mask.all():  # no False voxel: scipy's answer (edt's is infinite)
        return distance_transform_edt(mask)
    squared = edt.edtsq(mask, parallel=max(1, torch.get_num_threads()))
    return np.sqrt(squared, dtype=np.float64)


def _lattice_values(sdf: ExactSDF, points: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """:meth:`ExactSDF.query`'s thickened signed distances (D, H, W) at the lattice ``points``
    (D * H * W, 3) (flattened (z, y, x)), from winding numbers at the samples of even indices
    only: each other sample takes its side across the segment from the even one at or below
    it (:meth:`ExactSDF.inside_across`; on the furniture wall 12k of 58k coarse samples get
    their own). The same values as ``query`` wherever the sides agree: its distances are the
    distance kernel's, bit for bit, and thickened in float32 as there."""
    if sdf.bvh is None or sdf.normal_sign:
        return sdf.query(points)[0].reshape(shape)
    dist = sdf.unsigned_distance(points)
    idx = np.indices(shape).reshape(3, -1)
    anchor_of = np.ravel_multi_index(idx - idx % 2, shape)
    inside = sdf.inside_across(points, dist, points, anchor_of)
    d32 = dist.astype(np.float32)
    return (np.where(inside, -d32, d32) - sdf.margin_m).astype(np.float64).reshape(shape)


def _rim_samples(
    vertices: np.ndarray, faces: np.ndarray, spacing: float
) -> tuple[cKDTree | None, float]:
    """Points at most ``spacing`` apart along the rims of a triangle soup (V, 3), (F, 3): the
    edges whose uses by the faces do not cancel (as many times a -> b as b -> a), with the
    vertices merged by exact position. -> (a tree of them or None: no rim, ``spacing``).

    An edge balanced by index is balanced by position too, so the net uses are counted by
    index first (one sort of the 3F directed edges) and only the few unbalanced ones are
    merged by position: 580k faces in a fraction of the full merge's time."""
    n = np.int64(len(vertices))
    a = faces.reshape(-1).astype(np.int64)
    b = faces[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    rims = _unbalanced(np.minimum(a, b), np.maximum(a, b), a < b, n)
    if rims is None:
        return None, spacing
    lo, hi, net = rims
    # the unbalanced edges' ends merged by position; their net uses summed per merged edge
    ends = np.concatenate([lo, hi])
    _, same = np.unique(np.ascontiguousarray(vertices[ends]), axis=0, return_inverse=True)
    same = same.reshape(-1)
    m = np.int64(same.max() + 1)
    lo_m, hi_m = same[: len(lo)], same[len(lo) :]
    flip = lo_m > hi_m
    key = np.minimum(lo_m, hi_m) * m + np.maximum(lo_m, hi_m)
    edges, slot = np.unique(key, return_inverse=True)
    total = np.bincount(slot, weights=np.where(flip, -net, net), minlength=len(edges))
    keep = np.flatnonzero(total != 0)
    if not len(keep):
        return None, spacing
    position = np.zeros((int(m), 3))
    position[same] = vertices[ends]
    start, end = position[edges[keep] // m], position[edges[keep] % m]
    steps = np.maximum(np.ceil(np.linalg.norm(end - start, axis=1) / spacing), 1).astype(int)
    which = np.repeat(np.arange(len(keep)), steps + 1)
    t = np.arange(len(which)) - np.repeat(np.cumsum(steps + 1) - (steps + 1), steps + 1)
    t = t / steps[which]
    return cKDTree(start[which] + t[:, None] * (end - start)[which]), spacing


def _unbalanced(
    lo: np.ndarray, hi: np.ndarray, forward: np.ndarray, n: np.int64
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Directed edge uses (lo, hi) (E,) int64 with lo <= hi, ``forward`` (E,): lo -> hi ->
    the edges whose uses do not cancel: (lo, hi, net uses lo -> hi) (K,), None if none."""
    key = (lo * n + hi) * 2 + forward
    used, count = np.unique(key, return_counts=True)
    edge = used >> 1
    net = np.where(used & 1, count, -count)
    # the two directions of an edge are neighbours in the sorted keys
    first = np.flatnonzero(np.r_[True, edge[1:] != edge[:-1]])
    net = np.add.reduceat(net, first)
    edge = edge[first]
    keep = net != 0
    if not keep.any():
        return None
    return edge[keep] // n, edge[keep] % n, net[keep].astype(np.float64)


def _band_samples(
    coarse: np.ndarray, n: np.ndarray, factor: int, voxel: float, band: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fine samples p of a lattice of ``n`` (x, y, z) samples every ``voxel`` metres that
    may lie within ``band`` of the surface: |sd(q)| - |p - q| <= band, q the nearest sample
    of the ``coarse`` lattice (D', H', W') every ``factor`` fine samples. -> (their flat
    indices (N,) in the fine (z, y, x) lattice, ascending; q's flat index (N,) in the coarse
    lattice; |p - q| (N,) metres).

    Only coarse samples within band + |p - q| (at most a fine cell's diagonal) of the
    surface have such neighbours, so only their blocks of fine samples are tested: no array
    the size of the fine grid but one byte a sample (a third of a grid is in the band on
    real furniture, ~3 % around a box cupboard). Same samples and values as testing all."""
    shape = tuple(int(k) for k in n[::-1])  # (z, y, x)
    near_q = [
        np.minimum(np.rint(np.arange(k) / factor).astype(np.int64), c - 1)
        for k, c in zip(shape, coarse.shape, strict=True)
    ]
    # |p - q| along each axis, per fine index: 0 or one voxel
    offset = [voxel * (np.arange(k) - q * factor) for k, q in zip(shape, near_q, strict=True)]
    reach = float(np.sqrt(sum(np.abs(o).max(initial=0.0) ** 2 for o in offset)))
    centres = np.nonzero(np.abs(coarse) - reach <= band * (1 + 1e-9) + 1e-12)
    q_of = np.abs(coarse[centres])
    # each such coarse sample's block of fine samples (those whose nearest coarse sample it
    # is: a run of indices per axis), tested at once by broadcasting to (M, bz, by, bx)
    blocks, valid, squared = [], [], []
    for axis, (c_idx, q, k, c) in enumerate(zip(centres, near_q, shape, coarse.shape, strict=True)):
        start = np.searchsorted(q, np.arange(c))  # each coarse index's first fine index
        count = np.diff(np.append(start, k))
        run = np.arange(int(count.max()))
        ok = run[None] < count[c_idx][:, None]  # (M, b): within the coarse sample's run
        fine_idx = np.where(ok, start[c_idx][:, None] + run[None], 0)
        along = [slice(None)] + [None] * 3  # this axis of the (M, bz, by, bx) block
        along[axis + 1] = slice(None)
        along = tuple(along)
        blocks.append(fine_idx[along])
        valid.append(ok[along])
        squared.append((offset[axis][fine_idx] ** 2)[along])
    # |p - q| summed z, y, x, as below and as a test of every sample sums it: the same bits
    gap = np.sqrt(squared[0] + squared[1] + squared[2])
    keep = valid[0] & valid[1] & valid[2] & (q_of[:, None, None, None] - gap <= band)
    mask = np.zeros(shape, dtype=bool)
    mask[tuple(np.broadcast_to(b, keep.shape)[keep] for b in blocks)] = True
    flat = np.flatnonzero(mask)  # ascending
    z, rest = np.divmod(flat, shape[1] * shape[2])
    y, x = np.divmod(rest, shape[2])
    gap = np.sqrt(offset[0][z] ** 2 + offset[1][y] ** 2 + offset[2][x] ** 2)
    q_flat = (near_q[0][z] * coarse.shape[1] + near_q[1][y]) * coarse.shape[2] + near_q[2][x]
    return flat, q_flat, gap


def _band_values(
    sdf: ExactSDF,
    pts: np.ndarray,
    q_sd: np.ndarray,
    gap: np.ndarray,
    anchors: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Exact signed distances (thickened) at the band samples ``pts`` (N, 3), given each
    one's nearest coarse sample q: its exact (thickened) value ``q_sd`` (N,) and distance
    ``gap`` (N,) metres; ``anchors``: q's index (N,) into the coarse samples' positions
    (M, 3), from which the winding number is carried across the triangles between.

    The winding number costs 5-10x the closest point, and real furniture puts a third of a
    grid in the band, so the side is carried wherever no surface can lie between two points
    whose distances are known: where |p - q| is less than the sum of their distances to the
    surface, their free balls meet, and the segment between them lies in the two (76 % of
    the band of a furniture wall, against 67 % where one ball had to hold the other point).
    The rest take q's winding number plus the signed count of the triangles the segment
    q -> p crosses (:meth:`ExactSDF.inside_across`): one winding number per coarse sample
    rather than per fine one. (Across the holes of a non-watertight mesh the winding number
    crosses 1/2 in free space; there the carried sign may differ, as it does between the
    fast winding number's approximation orders.)"""
    q_raw = q_sd + sdf.margin_m  # the surface's own signed distance at q
    # |sd| is 1-Lipschitz: the surface is within |sd(q)| + |p - q| of p (with float slack),
    # a bound that halves the closest-point searches on real furniture
    dist = sdf.unsigned_distance(pts, bound=(np.abs(q_raw) + gap) * (1 + 1e-5) + 1e-6)
    inside = q_raw < 0
    # q's sign counts only off the surface, and the balls must hold the other point by more
    # than the float32 error of the distances (points on a face's plane are common)
    tol = 1e-4
    sure = (np.abs(q_raw) > tol) & (gap + tol < dist + np.abs(q_raw))
    unsure = np.flatnonzero(~sure)
    if len(unsure) and anchors is None:
        inside[unsure] = sdf.inside_at(pts[unsure], dist[unsure])
    elif len(unsure):
        q_index, q_points = anchors
        inside[unsure] = sdf.inside_across(pts[unsure], dist[unsure], q_points, q_index[unsure])
    return (np.where(inside, -dist, dist) - sdf.margin_m).astype(np.float32)


def _trilinear(grid: SDFGrid, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    # The torch reference (and the CUDA path) of the fused CPU kernel. One pass computes the
    # value and its analytic gradient (8 gathers) on contiguous per-axis vectors.
    vals = grid.values.view(-1)
    nz, ny, nx = grid.values.shape[-3:]
    inv = 1.0 / grid.voxel
    pt = p.to(vals.dtype).t()
    axes, fracs, outs = [], [], []
    for a, n in enumerate((nx, ny, nz)):
        u = (pt[a] - grid.origin[a]) * inv
        c = u.clamp(0.0, n - 1.0)
        outs.append(u - c)
        cell = c.floor().clamp_(max=n - 2.0)
        fracs.append(c - cell)
        axes.append(cell.long())
    fx, fy, fz = fracs
    base = (axes[2] * ny + axes[1]) * nx + axes[0]
    sy, sz = nx, nx * ny
    c000, c100 = vals.take(base), vals.take(base + 1)
    c010, c110 = vals.take(base + sy), vals.take(base + sy + 1)
    c001, c101 = vals.take(base + sz), vals.take(base + sz + 1)
    c011, c111 = vals.take(base + sz + sy), vals.take(base + sz + sy + 1)
    # interpolate along x, then y, then z, keeping the partial derivatives
    d00, d10, d01, d11 = c100 - c000, c110 - c010, c101 - c001, c111 - c011
    c00, c10 = c000 + fx * d00, c010 + fx * d10
    c01, c11 = c001 + fx * d01, c011 + fx * d11
    e0, e1 = c10 - c00, c11 - c01
    c0, c1 = c00 + fy * e0, c01 + fy * e1
    gz = c1 - c0
    value = c0 + fz * gz
    dx0, dx1 = d00 + fy * (d10 - d00), d01 + fy * (d11 - d01)
    gx = dx0 + fz * (dx1 - dx0)
    gy = e0 + fz * (e1 - e0)
    grads = [gx.mul_(inv), gy.mul_(inv), gz.mul_(inv)]
    dist2 = outs[0].square() + outs[1].square() + outs[2].square()
    if bool(dist2.max() > 0):
        # outside the grid: add the distance to it; clamped axes carry that distance's gradient
        dist = dist2.sqrt_()
        value = value + dist * grid.voxel
        safe = dist.clamp(min=1e-12)
        grads = [torch.where(o != 0, o / safe, g) for o, g in zip(outs, grads, strict=True)]
    grad = torch.stack(grads, -1)
    return value, grad


class _TrilinearSDF(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points, grid: SDFGrid):
        value, grad = grid.value_and_grad(points)
        ctx.save_for_backward(grad)
        return value.to(points.dtype).view(points.shape[:-1])

    @staticmethod
    def backward(ctx, grad_out):
        (grad,) = ctx.saved_tensors
        # the search's 120k points a step: one kernel, where the broadcast product took ~4x
        # the instructions (the same products, bitwise)
        scaled = scale_rows(grad_out, grad)
        if scaled is None:
            scaled = (grad_out.reshape(-1, 1) * grad).to(grad_out.dtype)
        return scaled.view(*grad_out.shape, 3), None

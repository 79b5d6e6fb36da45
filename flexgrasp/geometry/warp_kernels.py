"""Fused CPU kernels (NVIDIA Warp, which the anny body model already depends on).

Warp runs a CPU launch on one thread, and releases the GIL while it runs: large launches
are split into one chunk per core, run side by side (:func:`_launch_split`).

Trilinear reads of a distance lattice at hundreds of thousands of points per step dominate
the search and the grasp prior (BPS encodings under rotation, hand-to-object distances). In
torch they take ~40 elementwise passes and 8 gathers over the points; one Warp kernel does
the same arithmetic per point in a single pass, ~6x faster on a CPU. The torch version in
:mod:`flexgrasp.geometry.sdf` stays the reference (and the path for CUDA tensors); the
tests check that both agree.

The hottest loops (the trilinear reads, the connectivity term's breadth-first search, the
kinematic chain, anny's sparse skinning product) are C++ snippets (``wp.func_native``) that
Warp compiles with its kernels:
over raw pointers into contiguous arrays they take 1.2-4x fewer instructions than Warp's
generated code, which wraps every array index for negative indexing (the skinning product:
~4x fewer than torch's MKL kernel), and they can prefetch.

Warp compiles the kernels once (~2 s) and caches them on disk (``~/.cache/warp``).
"""

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from flexgrasp.geometry.warp_launch import array
from flexgrasp.geometry.warp_launch import launch as launch_kernel

#: below this many points a launch is not split (the threads' overhead would dominate).
#: Between torch's operations, torch's OpenMP thread still spins on the other core (libgomp,
#: ``GOMP_SPINCOUNT``: flexgrasp/openmp.py) when a split launch wants it, and the chunk waits
#: for it: a trilinear read right after a parallel torch product took, split / whole, 2.06 /
#: 1.80 ms at 20k points, 6.6 / 6.1 at 100k, 10.5 / 11.9 at 200k, 30 / 43 at 745k (the
#: slowed machine, session 35); a search step of 32 candidates on two threads was 3-9 ms
#: shorter with this at 150k than at 20k (the same results: points are independent)
_SPLIT_MIN = 150_000
#: a sparse product is split over the cores from this many multiply-adds (nonzeros times
#: columns), for the same reason: anny's skinning product after a torch product, split /
#: whole, 0.88 / 0.51 ms for 1,500 vertices of 32 bodies, 3.3 / 2.9 ms for 13,718 of 32,
#: 53 / 78 ms for 13,718 of 512
_CSR_SPLIT_WORK = 64_000_000
#: trilinear reads prefetch the corners of the point this many on, from lattices of this many
#: bytes (beyond a core's L2 cache): the search's obstacle reads, 472k points a step on the
#: bench's furniture wall (1 cm voxels, 19 MB), 16.2 -> 9.1 ms; on the demo cupboard at 1 cm
#: (4.9 MB) 5.5 -> 3.5 ms, at 1.5 cm (1.5 MB, in cache) 5 % slower with it, so without
#: (one thread; distances 4, 16, 64, 256: 12.7, 9.1, 10.0, 11.5 ms on the wall)
_PREFETCH_AHEAD = 16
_PREFETCH_BYTES = 2 << 20


def quiet_warp() -> None:
    """Warp prints its banner and every module load to stdout at its default log level;
    keep them (and only them) out of the user's output."""
    try:
        import warp as wp

        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    except Exception:  # noqa: BLE001 - no Warp: nothing to silence
        pass


@functools.cache
def _warp():
    """The initialized warp module, or None when Warp cannot be used here."""
    try:
        quiet_warp()
        import warp as wp

        wp.init()
    except Exception:  # noqa: BLE001 - any failure means: use the torch / igl path
        return None
    return wp


#: Trilinear reads of points [lo, hi) in C++ (``wp.func_native``; why: :data:`_COMPONENTS_SNIPPET`):
#: the arithmetic of the torch reference in the same order, statement by statement (no
#: contraction into fused multiply-adds: bitwise the results of the Warp-language kernel it
#: replaced), over raw pointers: 151 -> 105 instructions a point. The arrays are contiguous:
#: ``vals`` the lattice flattened (z, y, x), ``pts`` and ``out_grad`` (N, 3), ``out_value`` (N,).
#: ``ahead`` > 0: the corners of the point that many on are prefetched (a hint: no result
#: changes), where the lattice is larger than a core's cache (:data:`_PREFETCH_BYTES`).
_TRILINEAR_SNIPPET = r"""
    const float* lattice = vals.data;
    const float* p = (const float*)pts.data;
    float* value_out = out_value.data;
    float* grad_out = (float*)out_grad.data;
    const float mx = static_cast<float>(nx - 1);
    const float my = static_cast<float>(ny - 1);
    const float mz = static_cast<float>(nz - 1);
    // one index and two strides for the eight corners
    const int sy = nx, sz = nx * ny;
    for (int i = lo; i < hi; ++i) {
        if (ahead > 0 && i + ahead < hi) {
            // the cache lines of the corners of the point ``ahead`` on, asked for now: a
            // lattice beyond a core's cache is read at memory's latency, point after point
            const int j = i + ahead;
            const float qx = wp::clamp((p[3 * j] - origin[0]) * inv_voxel, 0.0f, mx);
            const float qy = wp::clamp((p[3 * j + 1] - origin[1]) * inv_voxel, 0.0f, my);
            const float qz = wp::clamp((p[3 * j + 2] - origin[2]) * inv_voxel, 0.0f, mz);
            const int cell = (static_cast<int>(qz) * ny + static_cast<int>(qy)) * nx
                + static_cast<int>(qx);
            __builtin_prefetch(lattice + cell);
            __builtin_prefetch(lattice + cell + sy);
            __builtin_prefetch(lattice + cell + sz);
            __builtin_prefetch(lattice + cell + sz + sy);
        }
        const float ux = (p[3 * i] - origin[0]) * inv_voxel;
        const float uy = (p[3 * i + 1] - origin[1]) * inv_voxel;
        const float uz = (p[3 * i + 2] - origin[2]) * inv_voxel;
        const float cx = wp::clamp(ux, 0.0f, mx);
        const float cy = wp::clamp(uy, 0.0f, my);
        const float cz = wp::clamp(uz, 0.0f, mz);
        const float ox = ux - cx, oy = uy - cy, oz = uz - cz;
        const int ix = wp::min(static_cast<int>(wp::floor(cx)), nx - 2);
        const int iy = wp::min(static_cast<int>(wp::floor(cy)), ny - 2);
        const int iz = wp::min(static_cast<int>(wp::floor(cz)), nz - 2);
        const float fx = cx - static_cast<float>(ix);
        const float fy = cy - static_cast<float>(iy);
        const float fz = cz - static_cast<float>(iz);
        const float* c = lattice + ((iz * ny + iy) * nx + ix);
        const float c000 = c[0], c100 = c[1], c010 = c[sy], c110 = c[sy + 1];
        const float c001 = c[sz], c101 = c[sz + 1], c011 = c[sz + sy], c111 = c[sz + sy + 1];
        // x, then y, then z, keeping the partial derivatives; t holds each product on its
        // own, so that no product and sum fuse
        const float d00 = c100 - c000, d10 = c110 - c010, d01 = c101 - c001, d11 = c111 - c011;
        float t;
        t = fx * d00; const float c00 = c000 + t;
        t = fx * d10; const float c10 = c010 + t;
        t = fx * d01; const float c01 = c001 + t;
        t = fx * d11; const float c11 = c011 + t;
        const float e0 = c10 - c00, e1 = c11 - c01;
        t = fy * e0; const float c0 = c00 + t;
        t = fy * e1; const float c1 = c01 + t;
        float gz = c1 - c0;
        t = fz * gz; float value = c0 + t;
        t = fy * (d10 - d00); const float dx0 = d00 + t;
        t = fy * (d11 - d01); const float dx1 = d01 + t;
        t = fz * (dx1 - dx0); float gx = (dx0 + t) * inv_voxel;
        t = fz * (e1 - e0); float gy = (e0 + t) * inv_voxel;
        gz = gz * inv_voxel;
        float r2 = ox * ox;
        t = oy * oy; r2 = r2 + t;
        t = oz * oz; r2 = r2 + t;
        const float dist = wp::sqrt(r2);
        if (dist > 0.0f) {
            // outside the lattice: add the distance to it; clamped axes carry its gradient
            t = dist * voxel;
            value = value + t;
            if (ox != 0.0f) gx = ox / dist;
            if (oy != 0.0f) gy = oy / dist;
            if (oz != 0.0f) gz = oz / dist;
        }
        value_out[i] = value;
        grad_out[3 * i] = gx;
        grad_out[3 * i + 1] = gy;
        grad_out[3 * i + 2] = gz;
    }
"""

#: ``out[i] = s[i] * v[i]`` for rows [lo, hi) of (N, 3) vectors: the chain rule of a distance
#: read, which torch's broadcast product ran at ~35 instructions a row
_SCALE_ROWS_SNIPPET = r"""
    const float* scale = s.data;
    const float* vec = (const float*)v.data;
    float* o = (float*)out.data;
    for (int i = lo; i < hi; ++i) {
        o[3 * i] = scale[i] * vec[3 * i];
        o[3 * i + 1] = scale[i] * vec[3 * i + 1];
        o[3 * i + 2] = scale[i] * vec[3 * i + 2];
    }
"""


@functools.cache
def _kernel():
    """The compiled trilinear kernel and the row-scaling kernel (one thread each, over the
    range it is given), or None when Warp cannot be used here."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_TRILINEAR_SNIPPET)
    def trilinear_range(
        vals: wp.array(dtype=wp.float32),
        nx: int,
        ny: int,
        nz: int,
        pts: wp.array(dtype=wp.vec3),
        origin: wp.vec3,
        inv_voxel: float,
        voxel: float,
        ahead: int,
        lo: int,
        hi: int,
        out_value: wp.array(dtype=wp.float32),
        out_grad: wp.array(dtype=wp.vec3),
    ):
        """The snippet is the body."""

    @wp.kernel
    def trilinear_value_grad(
        vals: wp.array(dtype=wp.float32),
        nx: int,
        ny: int,
        nz: int,
        pts: wp.array(dtype=wp.vec3),
        origin: wp.vec3,
        inv_voxel: float,
        voxel: float,
        ahead: int,
        lo: int,
        hi: int,
        out_value: wp.array(dtype=wp.float32),
        out_grad: wp.array(dtype=wp.vec3),
    ):
        trilinear_range(
            vals, nx, ny, nz, pts, origin, inv_voxel, voxel, ahead, lo, hi, out_value, out_grad
        )

    @wp.func_native(_SCALE_ROWS_SNIPPET)
    def scale_range(
        s: wp.array(dtype=wp.float32),
        v: wp.array(dtype=wp.vec3),
        lo: int,
        hi: int,
        out: wp.array(dtype=wp.vec3),
    ):
        """The snippet is the body."""

    @wp.kernel
    def scale_rows(
        s: wp.array(dtype=wp.float32),
        v: wp.array(dtype=wp.vec3),
        lo: int,
        hi: int,
        out: wp.array(dtype=wp.vec3),
    ):
        scale_range(s, v, lo, hi, out)

    return wp, trilinear_value_grad, scale_rows


def warp_available() -> bool:
    return _kernel() is not None


@functools.cache
def _pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="flexgrasp-warp")


# a forked child has none of its parent's pool threads, and an inherited executor would queue
# its chunks for them forever (the search's helper processes, search/split.py): it starts its
# own pools
os.register_at_fork(after_in_child=_pool.cache_clear)


def _split_workers() -> int:
    """The chunks a large launch is split into: one per torch thread, at most 8."""
    return max(1, min(torch.get_num_threads(), 8))


def start_split_threads() -> None:
    """Start now the pool threads that run the chunks of split launches (they start on first
    use): for a caller counting per-thread work from here on (``bench/search.py``)."""
    helpers = _split_workers() - 1  # the calling thread runs one chunk itself
    if helpers > 0:  # a barrier of that many parties holds each thread until all have started
        barrier = threading.Barrier(helpers)
        for f in [_pool(helpers).submit(barrier.wait) for _ in range(helpers)]:
            f.result()


def _launch_split(launch, n: int, min_items: int | None = None) -> None:
    """Run ``launch(lo, hi)`` over [0, n) in one chunk per torch thread (side by side: Warp
    releases the GIL during a CPU launch), or at once below ``min_items`` items (where the
    threads' overhead would dominate). The calling thread runs the first chunk itself rather
    than waiting for the pool's threads to run them all."""
    workers = _split_workers()
    if workers == 1 or n < (_SPLIT_MIN if min_items is None else min_items):
        launch(0, n)
        return
    bounds = np.linspace(0, n, workers + 1).astype(int)
    pool = _pool(workers - 1)
    futures = [pool.submit(launch, int(bounds[i]), int(bounds[i + 1])) for i in range(1, workers)]
    launch(int(bounds[0]), int(bounds[1]))
    for f in futures:
        f.result()


def _launch_rows(wp, kernel, rows: int, inputs: list, outputs: list, min_items: int) -> None:
    """``kernel(*inputs, offset, *outputs)`` with one thread per row of [0, rows), split as
    :func:`_launch_split` splits (each chunk's kernel adds ``offset`` to its thread id)."""

    def launch(lo: int, hi: int) -> None:
        launch_kernel(wp, kernel, hi - lo, [*inputs, lo, *outputs])

    if rows:
        _launch_split(launch, rows, min_items=min_items)


def trilinear_value_grad(
    values: torch.Tensor, origin: torch.Tensor, voxel: float, points: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """values (D, H, W) float32 CPU lattice, origin (3,) metres, points (N, 3) -> value (N,),
    gradient (N, 3); None where the kernel does not apply (not on the CPU, no Warp)."""
    if values.device.type != "cpu" or points.device.type != "cpu":
        return None
    compiled = _kernel()
    if compiled is None:
        return None
    wp, kernel, _ = compiled
    pts = points.detach().to(torch.float32).contiguous()
    n = len(pts)
    value = torch.empty(n, dtype=torch.float32)
    grad = torch.empty(n, 3, dtype=torch.float32)
    if n == 0:
        return value, grad
    o = wp.vec3(*origin.tolist())
    nz, ny, nx = values.shape
    ahead = _PREFETCH_AHEAD if values.numel() * 4 > _PREFETCH_BYTES else 0
    head = [array(wp, values.contiguous().reshape(-1)), nx, ny, nz, array(wp, pts, wp.vec3)]
    head += [o, 1.0 / voxel, float(voxel), ahead]
    outputs = [array(wp, value), array(wp, grad, wp.vec3)]

    def launch(lo: int, hi: int) -> None:
        launch_kernel(wp, kernel, 1, [*head, lo, hi, *outputs])

    _launch_split(launch, n)
    return value, grad


def scale_rows(scale: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor | None:
    """scale (N,), vectors (N, 3), float32 on the CPU -> (N, 3) ``scale[:, None] * vectors``
    (bitwise), or None where the kernel does not apply (not float32 CPU tensors, no Warp)."""
    if not (scale.device.type == vectors.device.type == "cpu"):
        return None
    if scale.dtype != torch.float32 or vectors.dtype != torch.float32:
        return None
    compiled = _kernel()
    if compiled is None:
        return None
    wp, _, kernel = compiled
    s = scale.detach().reshape(-1).contiguous()
    v = vectors.detach().reshape(-1, 3).contiguous()
    out = torch.empty_like(v)
    args = [array(wp, s), array(wp, v, wp.vec3)]

    def launch(lo: int, hi: int) -> None:
        launch_kernel(wp, kernel, 1, [*args, lo, hi, array(wp, out, wp.vec3)])

    _launch_split(launch, len(v))
    return out


@functools.cache
def _mesh_kernel():
    wp = _warp()
    if wp is None:
        return None

    @wp.func
    def write_closest(
        q: wp.MeshQueryPoint,
        mesh: wp.uint64,
        p: wp.vec3,
        i: int,
        out_dist: wp.array(dtype=wp.float32),
        out_inside: wp.array(dtype=wp.int32),
        out_closest: wp.array(dtype=wp.vec3),
    ):
        if q.result:
            c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
            out_closest[i] = c
            out_dist[i] = wp.length(p - c)
            out_inside[i] = wp.where(q.sign < 0.0, 1, 0)
        else:  # no face (all degenerate): nothing to be inside of
            out_closest[i] = p
            out_dist[i] = 1.0e10
            out_inside[i] = 0

    @wp.kernel
    def closest_point_and_sign(
        mesh: wp.uint64,
        pts: wp.array(dtype=wp.vec3),
        accuracy: float,
        normal_sign: int,
        out_dist: wp.array(dtype=wp.float32),
        out_inside: wp.array(dtype=wp.int32),
        out_closest: wp.array(dtype=wp.vec3),
    ):
        i = wp.tid()
        p = pts[i]
        if normal_sign != 0:
            # the side from the angle-weighted pseudo-normal at the closest point: exact on
            # one closed, consistently wound surface, and no dearer than the closest point
            q = wp.mesh_query_point_sign_normal(mesh, p, 1.0e10, 1.0e-3)
            write_closest(q, mesh, p, i, out_dist, out_inside, out_closest)
        else:
            q = wp.mesh_query_point_sign_winding_number(mesh, p, 1.0e10, accuracy, 0.5)
            write_closest(q, mesh, p, i, out_dist, out_inside, out_closest)

    @wp.kernel
    def closest_distance(
        mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), out_dist: wp.array(dtype=wp.float32)
    ):
        i = wp.tid()
        p = pts[i]
        q = wp.mesh_query_point_no_sign(mesh, p, 1.0e10)
        out_dist[i] = wp.float32(1.0e10)
        if q.result:
            out_dist[i] = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))

    @wp.kernel
    def signed_distance_near_grid(
        mesh: wp.uint64,
        pts: wp.array(dtype=wp.vec3),
        vals: wp.array3d(dtype=wp.float32),
        origin: wp.vec3,
        voxel: float,
        margin: float,
        accuracy: float,
        within: float,
        out_value: wp.array(dtype=wp.float32),
        out_grad: wp.array(dtype=wp.vec3),
        out_winding: wp.array(dtype=wp.int32),
    ):
        # The exact distance from the closest point; the side from a lattice corner of the
        # point's cell whose free ball meets the point's (no surface lies between them: the
        # corners hold exact distances near surfaces), else from the winding number (~14x
        # the closest point's cost). The closest point is searched within ``within`` first
        # (the hierarchy prunes more: ~2.1k against ~2.9k instructions a point on the demo
        # cupboard, the same point), then anywhere
        i = wp.tid()
        p = pts[i]
        q = wp.mesh_query_point_no_sign(mesh, p, within)
        if not q.result:
            q = wp.mesh_query_point_no_sign(mesh, p, 1.0e10)
        if not q.result:  # no face (all degenerate): nothing to be inside of
            out_value[i] = 1.0e10
            out_grad[i] = wp.vec3(0.0, 0.0, 1.0)
            out_winding[i] = 0
            return
        c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
        d = wp.length(p - c)
        nz = vals.shape[0]
        ny = vals.shape[1]
        nx = vals.shape[2]
        u = (p - origin) / voxel
        ix = int(wp.floor(u[0]))
        iy = int(wp.floor(u[1]))
        iz = int(wp.floor(u[2]))
        sign = float(0.0)  # noqa: UP018 - Warp mutates only constructor-declared variables
        if ix >= 0 and iy >= 0 and iz >= 0 and ix < nx - 1 and iy < ny - 1 and iz < nz - 1:
            for k in range(8):
                dx = k % 2
                dy = (k // 2) % 2
                dz = k // 4
                node = origin + voxel * wp.vec3(float(ix + dx), float(iy + dy), float(iz + dz))
                raw = vals[iz + dz, iy + dy, ix + dx] + margin  # the corner's own distance
                if sign == 0.0 and wp.length(p - node) < d + wp.abs(raw):
                    sign = wp.where(raw < 0.0, -1.0, 1.0)
        winding = int(0)  # noqa: UP018
        if sign == 0.0:
            w = wp.mesh_query_point_sign_winding_number(mesh, p, 1.0e10, accuracy, 0.5)
            sign = wp.where(w.sign < 0.0, -1.0, 1.0)
            winding = 1
        out_value[i] = sign * d - margin
        out_grad[i] = sign * (p - c) / wp.max(d, 1.0e-12)
        out_winding[i] = winding

    @wp.kernel
    def closest_distance_within(
        mesh: wp.uint64,
        pts: wp.array(dtype=wp.vec3),
        bound: wp.array(dtype=wp.float32),
        out_dist: wp.array(dtype=wp.float32),
    ):
        i = wp.tid()
        p = pts[i]
        q = wp.mesh_query_point_no_sign(mesh, p, bound[i])
        out_dist[i] = wp.float32(-1.0)  # nothing within the bound: searched again
        if q.result:
            out_dist[i] = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))

    return wp, (
        closest_point_and_sign,
        closest_distance,
        signed_distance_near_grid,
        closest_distance_within,
    )


@functools.cache
def _winding_kernel():
    """The kernel of Warp's own winding number alone (the one that
    ``mesh_query_point_sign_winding_number`` takes its side from, without the closest point
    that query finds first), through a native snippet: in a module of its own, so that a
    Warp whose headers lack the function loses this kernel only. None where unusable."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native("return wp::mesh_query_winding_number(mesh, p, accuracy);")
    def winding_number(mesh: wp.uint64, p: wp.vec3, accuracy: float) -> float:
        return wp.float32(0.0)  # never run (the snippet is): it names `wp` for the annotations

    @wp.kernel(module="unique")
    def winding_values(
        mesh: wp.uint64,
        pts: wp.array(dtype=wp.vec3),
        accuracy: float,
        out_winding: wp.array(dtype=wp.float32),
    ):
        i = wp.tid()
        out_winding[i] = winding_number(mesh, pts[i], accuracy)

    try:
        wp.load_module(winding_values.module, device="cpu")
    except Exception:  # noqa: BLE001 - no such native function here: the full query serves
        return None
    return winding_values


#: The signed count of the mesh's triangles that the segment a -> b crosses (+1 from a
#: triangle's front, the side its counter-clockwise normal points to, to its back; -1 the
#: other way), in double precision, over the triangles of the hierarchy's leaves that the
#: segment's box overlaps; :data:`CROSSING_UNSURE` where the segment meets a triangle at an
#: edge or a vertex or ends on it (1e-7 of a barycentric coordinate, 0.1 micrometre of the
#: plane): there a crossing may count twice or not at all. An end in a triangle's plane but
#: beside it sees it edge on, with no solid angle: it counts nothing (lattices often lie in
#: the planes of furniture's faces, which a grid's bounds start from).
_CROSSINGS_SNIPPET = r"""
    wp::Mesh mesh = wp::mesh_get(id);
    const double PLANE = 1e-7, EDGE = 1e-7;
    const double a0 = a[0], a1 = a[1], a2 = a[2];
    const double d0 = b[0] - a0, d1 = b[1] - a1, d2 = b[2] - a2;
    const float lo0 = wp::min(a[0], b[0]) - 1e-6f, hi0 = wp::max(a[0], b[0]) + 1e-6f;
    const float lo1 = wp::min(a[1], b[1]) - 1e-6f, hi1 = wp::max(a[1], b[1]) + 1e-6f;
    const float lo2 = wp::min(a[2], b[2]) - 1e-6f, hi2 = wp::max(a[2], b[2]) + 1e-6f;
    int stack[64];
    stack[0] = *mesh.bvh.root;
    int count = 1, sum = 0;
    while (count) {
        const int node = stack[--count];
        const wp::BVHPackedNodeHalf nl = wp::bvh_load_node(mesh.bvh.node_lowers, node);
        const wp::BVHPackedNodeHalf nu = wp::bvh_load_node(mesh.bvh.node_uppers, node);
        if (nl.x > hi0 || nl.y > hi1 || nl.z > hi2 || nu.x < lo0 || nu.y < lo1 || nu.z < lo2)
            continue;
        if (!nl.b) {
            stack[count++] = nl.i;
            stack[count++] = nu.i;
            continue;
        }
        for (int k = nl.i; k < nu.i; ++k) {
            const int f = wp::bvh_load_int(mesh.bvh.primitive_indices, k);
            const wp::vec3 p = mesh.points[mesh.indices[3 * f]];
            const wp::vec3 q = mesh.points[mesh.indices[3 * f + 1]];
            const wp::vec3 r = mesh.points[mesh.indices[3 * f + 2]];
            const double e0 = (double)q[0] - p[0], e1 = (double)q[1] - p[1];
            const double e2 = (double)q[2] - p[2], g0 = (double)r[0] - p[0];
            const double g1 = (double)r[1] - p[1], g2 = (double)r[2] - p[2];
            const double n0 = e1 * g2 - e2 * g1, n1 = e2 * g0 - e0 * g2, n2 = e0 * g1 - e1 * g0;
            const double nn = sqrt(n0 * n0 + n1 * n1 + n2 * n2);
            if (nn < 1e-20) continue;  // no area: no solid angle, nothing to cross
            const double pa0 = a0 - p[0], pa1 = a1 - p[1], pa2 = a2 - p[2];
            const double da = (n0 * pa0 + n1 * pa1 + n2 * pa2) / nn;
            const double db = da + (n0 * d0 + n1 * d1 + n2 * d2) / nn;
            if ((da > PLANE && db > PLANE) || (da < -PLANE && db < -PLANE)) continue;
            const double ee = e0 * e0 + e1 * e1 + e2 * e2, eg = e0 * g0 + e1 * g1 + e2 * g2;
            const double gg = g0 * g0 + g1 * g1 + g2 * g2, den = ee * gg - eg * eg;
            // the smallest barycentric coordinate of the point a + t (b - a) projected on
            // the triangle's plane (< 0: beside it)
            auto least = [&](double t) {
                const double x0 = pa0 + t * d0, x1 = pa1 + t * d1, x2 = pa2 + t * d2;
                const double xe = x0 * e0 + x1 * e1 + x2 * e2, xg = x0 * g0 + x1 * g1 + x2 * g2;
                const double v = (gg * xe - eg * xg) / den, w = (ee * xg - eg * xe) / den;
                const double u = 1.0 - v - w, vw = v < w ? v : w;
                return u < vw ? u : vw;
            };
            const bool a_on = fabs(da) <= PLANE, b_on = fabs(db) <= PLANE;
            if (a_on || b_on) {
                // an end in the plane sees the triangle edge on (no solid angle) unless it
                // lies on it: then it is on the surface, and nothing is sure
                if ((a_on && least(0.0) >= -EDGE) || (b_on && least(1.0) >= -EDGE))
                    return CROSSING_UNSURE;
                continue;
            }
            const double at = least(da / (da - db));
            if (at < -EDGE) continue;  // beside the triangle
            if (at <= EDGE) return CROSSING_UNSURE;  // through an edge or a vertex
            sum += da > 0.0 ? 1 : -1;
        }
    }
    return sum;
"""
#: what :data:`_CROSSINGS_SNIPPET` returns where a crossing is not sure
CROSSING_UNSURE = 1 << 20


@functools.cache
def _crossing_kernel():
    """The signed crossings of segments (:data:`_CROSSINGS_SNIPPET`), in a module of its own,
    so that a Warp whose headers lack what it calls loses this kernel only. None where
    unusable."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_CROSSINGS_SNIPPET.replace("CROSSING_UNSURE", str(CROSSING_UNSURE)))
    def crossings(id: wp.uint64, a: wp.vec3, b: wp.vec3) -> int:
        return 0  # never run (the snippet is)

    @wp.kernel(module="unique")
    def segment_crossings(
        mesh: wp.uint64,
        pts: wp.array(dtype=wp.vec3),
        ends: wp.array(dtype=wp.vec3),
        out_crossings: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        out_crossings[i] = crossings(mesh, pts[i], ends[i])

    try:
        wp.load_module(segment_crossings.module, device="cpu")
    except Exception:  # noqa: BLE001 - not compilable with this Warp: the callers fall back
        return None
    return segment_crossings


class MeshBVH:
    """A triangle mesh with its bounding-volume hierarchy, built once (Warp ``wp.Mesh``):
    exact closest points, and the inside/outside sign from the fast generalized winding
    number (Barill et al. 2018; robust to holes and several parts). Float32 coordinates.

    A query costs microseconds per point and nothing fixed, where libigl's functions
    rebuild their trees on every call (tens of ms for 15k faces).

    ``accuracy`` (Barill's beta: a cluster of triangles is summed as one dipole beyond
    ``accuracy`` times its radius): 1.5 against Warp's default 2.0 makes the winding number
    ~30 % cheaper. On the grids of 17 furniture-library models and the benches' kitchen wall
    (2.3M samples) the two gave the same side everywhere off the surface (> 0.1 mm) where
    the exact winding number is not within 0.1 of 1/2 (a hole's rim); they differed only on
    faces' planes, where the side is a tie. 1.0 flipped 253 such samples."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, accuracy: float = 1.5):
        compiled = _mesh_kernel()
        if compiled is None:
            raise RuntimeError("Warp is not usable here")
        wp, kernels = compiled
        self._kernel, self._distance_kernel, self._near_grid_kernel, self._within_kernel = kernels
        self._wp = wp
        self.accuracy = float(accuracy)
        self._points = wp.array(np.asarray(vertices, dtype=np.float32), dtype=wp.vec3, device="cpu")
        self._indices = wp.array(
            np.asarray(faces, dtype=np.int32).reshape(-1), dtype=wp.int32, device="cpu"
        )
        self._mesh = wp.Mesh(
            points=self._points, indices=self._indices, support_winding_number=True
        )

    def _run(
        self,
        kernel,
        points,
        outputs: list,
        min_items: int,
        extra: list | None = None,
        rows: list | None = None,
    ) -> None:
        """``kernel(mesh, points, *rows, *extra, *outputs)`` over the points (N, 3) (numpy or
        torch), split over the cores from ``min_items`` points; ``rows``: more float inputs,
        a row a point; ``outputs``: torch tensors (N, ...) or (N, 3) vec3."""
        wp = self._wp
        p = torch.as_tensor(points).detach().to(torch.float32).reshape(-1, 3).contiguous()
        extra = extra or []
        rows = [torch.as_tensor(r).detach().to(torch.float32).contiguous() for r in rows or []]

        def as_warp(t: torch.Tensor):
            return array(wp, t, wp.vec3 if t.dim() == 2 else None)

        def launch(lo: int, hi: int) -> None:
            args = [self._mesh.id, array(wp, p[lo:hi], wp.vec3)]
            args += [as_warp(r[lo:hi]) for r in rows] + extra
            launch_kernel(wp, kernel, hi - lo, args + [as_warp(t[lo:hi]) for t in outputs])

        if len(p):
            _launch_split(launch, len(p), min_items=min_items)

    def query(
        self, points: np.ndarray, normal_sign: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """points (N, 3) finite -> (unsigned distance (N,), inside (N,) bool, closest (N, 3)).

        normal_sign: the side from the closest point's pseudo-normal instead of the winding
        number (~5x cheaper; right only on one closed, consistently wound surface)."""
        n = len(np.reshape(points, (-1, 3)))
        dist = torch.empty(n, dtype=torch.float32)
        inside = torch.empty(n, dtype=torch.int32)
        closest = torch.empty(n, 3, dtype=torch.float32)
        # a winding number costs microseconds: worth two threads from 1,000 points
        extra = [self.accuracy, int(normal_sign)]
        self._run(self._kernel, points, [dist, inside, closest], min_items=1000, extra=extra)
        return dist.numpy(), inside.numpy().astype(bool), closest.numpy()

    def inside(self, points: np.ndarray) -> np.ndarray | None:
        """points (N, 3) finite -> (N,) bool, the generalized winding number above 1/2: the
        side :meth:`query` gives, without its closest points. None where this Warp cannot
        compute it alone (:func:`_winding_kernel`)."""
        # the float32 value above 1/2, the test of Warp's own signed query
        winding = self._winding_values(points)
        return None if winding is None else winding > 0.5

    def winding(self, points: np.ndarray) -> np.ndarray | None:
        """points (N, 3) finite -> (N,) float32: the generalized winding number whose side
        (above 1/2) :meth:`query` gives. None where this Warp cannot compute it alone."""
        return self._winding_values(points)

    def _winding_values(self, points: np.ndarray) -> np.ndarray | None:
        kernel = _winding_kernel()
        if kernel is None:
            return None
        out = torch.empty(len(np.reshape(points, (-1, 3))), dtype=torch.float32)
        self._run(kernel, points, [out], min_items=1000, extra=[self.accuracy])
        return out.numpy()

    def crossings(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray | None:
        """Segments starts (N, 3) -> ends (N, 3) -> (N,) int32: the signed count of triangles
        each crosses (+1 entering a triangle's back), by which the winding number at the end
        exceeds the one at the start, or :data:`CROSSING_UNSURE` where the segment touches an
        edge, a vertex or a triangle's plane. None where this Warp cannot compute it."""
        kernel = _crossing_kernel()
        if kernel is None:
            return None
        out = torch.empty(len(np.reshape(starts, (-1, 3))), dtype=torch.int32)
        self._run(kernel, starts, [out], min_items=2000, rows=[np.reshape(ends, (-1, 3))])
        return out.numpy()

    def distance(self, points: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """points (N, 3) finite -> unsigned distance (N,) to the closest point: no winding
        number, ~5x cheaper than :meth:`query`. ``bound`` (N,): distances (m) the closest
        points are known to be within (a point with none there is searched again without)."""
        dist = torch.empty(len(np.reshape(points, (-1, 3))), dtype=torch.float32)
        if bound is None:
            self._run(self._distance_kernel, points, [dist], min_items=2000)
            return dist.numpy()
        # the closest-point search prunes by its best distance so far: starting from a bound
        # that holds, it skips the nodes beyond it from the first, and finds the same face
        self._run(self._within_kernel, points, [dist], min_items=2000, rows=[bound])
        out = dist.numpy()
        missed = np.flatnonzero(out < 0)
        if len(missed):
            out[missed] = self.distance(np.reshape(points, (-1, 3))[missed])
        return out

    def signed_distance_near_grid(
        self,
        points: torch.Tensor,
        values: torch.Tensor,
        origin: torch.Tensor,
        voxel: float,
        margin: float,
        within: float = 1.0e10,
    ) -> tuple[torch.Tensor, torch.Tensor, int]:
        """Exact thickened signed distances (N,) and their gradients (N, 3) at points (N, 3)
        float32 near the surface, the inside/outside side taken from the lattice ``values``
        (D, H, W) (thickened by ``margin``; origin (3,), ``voxel`` metres) wherever a corner
        of the point's cell lies in the point's free ball, else from the winding number.
        ``within``: the distance (m) to the surface the points are expected within (a bound
        that speeds the closest-point search; a point further away is searched again without
        it). Returns also how many points needed a winding number."""
        wp = self._wp
        n = len(points)
        value = torch.empty(n, dtype=torch.float32)
        grad = torch.empty(n, 3, dtype=torch.float32)
        winding = torch.zeros(n, dtype=torch.int32)
        extra = [
            array(wp, values.contiguous()),
            wp.vec3(*origin.tolist()),
            float(voxel),
            float(margin),
            self.accuracy,
            float(within),
        ]
        self._run(self._near_grid_kernel, points, [value, grad, winding], 500, extra)
        return value, grad, int(winding.sum())


def mesh_bvh(vertices: np.ndarray, faces: np.ndarray) -> MeshBVH | None:
    """A :class:`MeshBVH`, or None where Warp cannot be used (callers fall back to libigl)."""
    if len(faces) == 0 or _mesh_kernel() is None:
        return None
    return MeshBVH(vertices, faces)


#: The breadth-first search of :func:`largest_component_mask` in C++ (a ``wp.func_native``
#: snippet, compiled by Warp's own compiler like any kernel): Warp's generated code for a
#: loop whose array indices come from data wraps every index for Python's negative indexing
#: and goes through its address and load helpers, ~4x the instructions of this loop over
#: raw pointers (119 bodies of 625 vertices: 23.5 -> 5.4 M instructions, 3.4 -> 1.2 ms).
#: The arrays are contiguous (the caller makes them so): ``keep`` and ``out`` (B, n) int32,
#: ``label`` and ``queue`` B * n of scratch.
_COMPONENTS_SNIPPET = r"""
    const int n = keep.shape[1];
    const int* kept = keep.data + (size_t)b * n;
    const int* off = offsets.data;
    const int* nb = neighbours.data;
    int* lab = label.data + (size_t)b * n;
    int* q = queue.data + (size_t)b * n;
    int* o = out.data + (size_t)b * n;
    // -1: kept, not reached yet; -2: removed (one read an edge below)
    for (int v = 0; v < n; ++v) lab[v] = kept[v] ? -1 : -2;
    int best = -1, most = 0, comp = 0;
    // breadth first from each kept vertex not yet reached, in ascending order: each
    // component's lowest vertex starts it, so the first of the largest holds the lowest
    // vertex (the tie rule)
    for (int start = 0; start < n; ++start) {
        if (lab[start] != -1) continue;
        lab[start] = comp;
        q[0] = start;
        int head = 0, tail = 1;
        while (head < tail) {
            const int v = q[head++];
            for (int j = off[v], end = off[v + 1]; j < end; ++j) {
                const int u = nb[j];
                if (lab[u] == -1) {
                    lab[u] = comp;
                    q[tail++] = u;
                }
            }
        }
        if (tail > most) {
            most = tail;
            best = comp;
        }
        ++comp;
    }
    for (int v = 0; v < n; ++v) o[v] = (best >= 0 && lab[v] == best) ? 1 : 0;
"""


@functools.cache
def _components_kernel():
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_COMPONENTS_SNIPPET)
    def largest_component_of(
        keep: wp.array2d(dtype=wp.int32),
        offsets: wp.array(dtype=wp.int32),
        neighbours: wp.array(dtype=wp.int32),
        b: int,
        label: wp.array(dtype=wp.int32),
        queue: wp.array(dtype=wp.int32),
        out: wp.array2d(dtype=wp.int32),
    ):
        """The snippet is the body."""

    @wp.kernel
    def largest_component(
        keep: wp.array2d(dtype=wp.int32),
        offsets: wp.array(dtype=wp.int32),
        neighbours: wp.array(dtype=wp.int32),
        offset: int,
        label: wp.array(dtype=wp.int32),
        queue: wp.array(dtype=wp.int32),
        out: wp.array2d(dtype=wp.int32),
    ):
        # one copy per thread: a breadth-first search over its kept vertices (each visited
        # once, each edge read twice: ~1.6x fewer instructions than a union-find over every
        # edge, two finds an edge)
        largest_component_of(keep, offsets, neighbours, wp.tid() + offset, label, queue, out)

    return wp, largest_component


@functools.lru_cache(maxsize=8)
def _adjacency(edges_bytes: bytes, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The graph of ``edges`` (E, 2) int32 (as bytes) over ``n`` vertices as CSR (scipy's):
    offsets (n + 1,) and neighbours, each vertex's in ascending order, repeated edges once."""
    from scipy.sparse import coo_matrix

    edges = np.frombuffer(edges_bytes, dtype=np.int32).reshape(-1, 2)
    if len(edges) and (edges.min() < 0 or edges.max() >= n):
        raise ValueError(f"edges name vertices outside 0..{n - 1} (keep has {n} columns)")
    rows, cols = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n, n)).tocsr()
    graph.sort_indices()
    return (
        torch.from_numpy(graph.indptr.astype(np.int32)),
        torch.from_numpy(graph.indices.astype(np.int32)),
    )


def largest_component_mask(edges: np.ndarray, keep: np.ndarray) -> np.ndarray | None:
    """(B, V) bool: the vertices of each copy's largest connected component of the graph
    ``edges`` (E, 2) restricted to its kept vertices ``keep`` (B, V) (a breadth-first search
    per copy, one copy per Warp thread; ties go to the component with the lowest vertex id,
    as in :func:`flexgrasp.geometry.graph.batched_components`). None where Warp is not
    usable."""
    compiled = _components_kernel()
    if compiled is None:
        return None
    wp, kernel = compiled
    keep_t = torch.from_numpy(np.ascontiguousarray(keep, dtype=np.int32))
    b, n = keep_t.shape
    edges_i = np.ascontiguousarray(edges, dtype=np.int32).reshape(-1, 2)
    offsets, neighbours = _adjacency(edges_i.tobytes(), n)
    label = torch.empty(b * n, dtype=torch.int32)
    queue = torch.empty(b * n, dtype=torch.int32)
    out = torch.empty(b, n, dtype=torch.int32)
    inputs = [array(wp, keep_t), array(wp, offsets), array(wp, neighbours)]
    outputs = [array(wp, label), array(wp, queue), array(wp, out)]
    _launch_rows(wp, kernel, b, inputs, outputs, min_items=64)
    return out.numpy().astype(bool)


#: The tree kernels' loops over one body's bones in C++ (``wp.func_native``, as
#: :data:`_COMPONENTS_SNIPPET`): the same Warp matrix functions in the same order (bitwise the
#: Warp-language kernels' results), over raw pointers into the contiguous (B, n) arrays.
#: Forward: W_b = (W_p K_b) L_b, t_b = W_p k_b + t_p, parents before their children.
_TREE_FORWARD_SNIPPET = r"""
    const int n = local.shape[1];
    const wp::mat33* L = local.data + (size_t)i * n;
    wp::mat33* R = out_r.data + (size_t)i * n;
    wp::vec3* T = out_t.data + (size_t)i * n;
    const int* parent_of = parent.data;
    const wp::mat33* K = k_rot.data;
    const wp::vec3* k = k_t.data;
    R[0] = L[0];
    T[0] = wp::vec3(0.0f);
    for (int b = 1; b < n; ++b) {
        const int p = parent_of[b];
        R[b] = wp::mul(wp::mul(R[p], K[b]), L[b]);
        T[b] = wp::add(wp::mul(R[p], k[b]), T[p]);
    }
"""

#: Backward, children first, so that a bone's adjoint is complete before it is passed on:
#: W_b = W_p K_b L_b gives dL_b = (W_p K_b)^T dW_b, dW_p += dW_b (K_b L_b)^T; t_b = W_p k_b
#: + t_p gives dW_p += dt_b k_b^T, dt_p += dt_b.
_TREE_BACKWARD_SNIPPET = r"""
    const int n = local.shape[1];
    const wp::mat33* L = local.data + (size_t)i * n;
    const wp::mat33* W = world_r.data + (size_t)i * n;
    wp::mat33* AR = adj_r.data + (size_t)i * n;
    wp::vec3* AT = adj_t.data + (size_t)i * n;
    wp::mat33* O = out_local.data + (size_t)i * n;
    const int* parent_of = parent.data;
    const wp::mat33* K = k_rot.data;
    const wp::vec3* k = k_t.data;
    for (int j = 0; j < n - 1; ++j) {
        const int b = n - 1 - j;
        const int p = parent_of[b];
        const wp::mat33 ar = AR[b];
        const wp::vec3 at = AT[b];
        O[b] = wp::mul(wp::transpose(wp::mul(W[p], K[b])), ar);
        AR[p] = wp::add(wp::add(AR[p], wp::mul(ar, wp::transpose(wp::mul(K[b], L[b])))),
                        wp::outer(at, k[b]));
        AT[p] = wp::add(AT[p], at);
    }
    O[0] = AR[0];
"""


@functools.cache
def _tree_kernels():
    """Forward and backward kernels of :func:`tree_transforms`, or None without Warp."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_TREE_FORWARD_SNIPPET)
    def compose(
        local: wp.array2d(dtype=wp.mat33),
        parent: wp.array(dtype=wp.int32),
        k_rot: wp.array(dtype=wp.mat33),
        k_t: wp.array(dtype=wp.vec3),
        i: int,
        out_r: wp.array2d(dtype=wp.mat33),
        out_t: wp.array2d(dtype=wp.vec3),
    ):
        """The snippet is the body."""

    @wp.func_native(_TREE_BACKWARD_SNIPPET)
    def compose_adjoint(
        local: wp.array2d(dtype=wp.mat33),
        parent: wp.array(dtype=wp.int32),
        k_rot: wp.array(dtype=wp.mat33),
        k_t: wp.array(dtype=wp.vec3),
        world_r: wp.array2d(dtype=wp.mat33),
        i: int,
        adj_r: wp.array2d(dtype=wp.mat33),
        adj_t: wp.array2d(dtype=wp.vec3),
        out_local: wp.array2d(dtype=wp.mat33),
    ):
        """The snippet is the body."""

    @wp.kernel
    def tree_forward(
        local: wp.array2d(dtype=wp.mat33),
        parent: wp.array(dtype=wp.int32),
        k_rot: wp.array(dtype=wp.mat33),
        k_t: wp.array(dtype=wp.vec3),
        offset: int,
        out_r: wp.array2d(dtype=wp.mat33),
        out_t: wp.array2d(dtype=wp.vec3),
    ):
        compose(local, parent, k_rot, k_t, wp.tid() + offset, out_r, out_t)

    @wp.kernel
    def tree_backward(
        local: wp.array2d(dtype=wp.mat33),
        parent: wp.array(dtype=wp.int32),
        k_rot: wp.array(dtype=wp.mat33),
        k_t: wp.array(dtype=wp.vec3),
        world_r: wp.array2d(dtype=wp.mat33),
        offset: int,
        adj_r: wp.array2d(dtype=wp.mat33),
        adj_t: wp.array2d(dtype=wp.vec3),
        out_local: wp.array2d(dtype=wp.mat33),
    ):
        i = wp.tid() + offset
        compose_adjoint(local, parent, k_rot, k_t, world_r, i, adj_r, adj_t, out_local)

    return wp, tree_forward, tree_backward


def _tree_inputs(wp, local, parent, k_rot, k_t) -> list:
    """The arrays both tree kernels start with."""
    return [
        array(wp, local, wp.mat33),
        array(wp, parent),
        array(wp, k_rot, wp.mat33),
        array(wp, k_t, wp.vec3),
    ]


class _TreeTransforms(torch.autograd.Function):
    @staticmethod
    def forward(ctx, local, parent, k_rot, k_t):
        wp, forward_kernel, _ = _tree_kernels()
        local = local.detach().contiguous()
        batch, n = local.shape[:2]
        out_r = torch.empty_like(local)
        out_t = local.new_empty(batch, n, 3)
        outs = [array(wp, out_r, wp.mat33), array(wp, out_t, wp.vec3)]
        inputs = _tree_inputs(wp, local, parent, k_rot, k_t)
        _launch_rows(wp, forward_kernel, batch, inputs, outs, 64)
        ctx.save_for_backward(local, parent, k_rot, k_t, out_r)
        return out_r, out_t

    @staticmethod
    def backward(ctx, grad_r, grad_t):
        wp, _, backward_kernel = _tree_kernels()
        local, parent, k_rot, k_t, world_r = ctx.saved_tensors
        batch = local.shape[0]
        # the kernel accumulates the parents' adjoints in place: work on copies
        adj_r = torch.zeros_like(world_r) if grad_r is None else grad_r.contiguous().clone()
        adj_t = (
            world_r.new_zeros(world_r.shape[:2] + (3,))
            if grad_t is None
            else grad_t.contiguous().clone()
        )
        out = torch.empty_like(local)
        inputs = _tree_inputs(wp, local, parent, k_rot, k_t) + [array(wp, world_r, wp.mat33)]
        outs = [
            array(wp, adj_r, wp.mat33),
            array(wp, adj_t, wp.vec3),
            array(wp, out, wp.mat33),
        ]
        _launch_rows(wp, backward_kernel, batch, inputs, outs, 64)
        return out, None, None, None


def tree_transforms(
    local: torch.Tensor, parent: torch.Tensor, k_rot: torch.Tensor, k_t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Rigid transforms composed along a tree, differentiable w.r.t. ``local``: W_0 = L_0,
    t_0 = 0; W_b = W_p K_b L_b, t_b = W_p k_b + t_p for p = parent[b] < b.

    local (B, n, 3, 3) float32 CPU rotations; parent (n,) int32 (parent[0] unused); k_rot
    (n, 3, 3), k_t (n, 3) constants (K_0 = I, k_0 = 0) -> W (B, n, 3, 3), t (B, n, 3). One
    kernel launch each way, against ~10 tensor operations per depth level of the tree in torch
    (a fixed cost that dominates a search step at small batches). None where the kernels do
    not apply (not on the CPU, not float32, no Warp)."""
    if local.device.type != "cpu" or local.dtype != torch.float32 or _tree_kernels() is None:
        return None
    return _TreeTransforms.apply(
        local,
        parent.to(torch.int32).contiguous(),
        k_rot.to(torch.float32).contiguous(),
        k_t.to(torch.float32).reshape(-1, 3).contiguous(),
    )


@functools.cache
def _rodrigues_kernels():
    """Forward and backward kernels of :func:`rodrigues`, or None without Warp."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func
    def coefficients(t: float, series_rad: float):
        # as rotations._rodrigues_coefficients: series below series_rad, closed forms above
        t2 = t * t
        t4 = t2 * t2
        c = wp.cos(t)
        s = wp.sin(t)
        a = 1.0 - t2 / 6.0 + t4 / 120.0
        b = 0.5 - t2 / 24.0 + t4 / 720.0
        da = -1.0 / 3.0 + t2 / 30.0 - t4 / 840.0
        db = -1.0 / 12.0 + t2 / 180.0 - t4 / 6720.0
        if t >= series_rad:
            a = s / t
            b = (1.0 - c) / t2
            da = (t * c - s) / (t2 * t)
            db = (t * s - 2.0 * (1.0 - c)) / (t4)
        return wp.vec3(c, a, b), wp.vec2(da, db)

    @wp.func
    def skew_part(m: wp.mat33):
        return wp.vec3(m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1])

    @wp.kernel
    def rodrigues_forward(
        v: wp.array(dtype=wp.vec3), series_rad: float, out: wp.array(dtype=wp.mat33)
    ):
        i = wp.tid()
        w = v[i]
        k, _ = coefficients(wp.length(w), series_rad)
        aw = k[1] * w
        bw = k[2] * w
        out[i] = wp.mat33(
            bw[0] * w[0] + k[0],
            bw[0] * w[1] - aw[2],
            bw[0] * w[2] + aw[1],
            bw[1] * w[0] + aw[2],
            bw[1] * w[1] + k[0],
            bw[1] * w[2] - aw[0],
            bw[2] * w[0] - aw[1],
            bw[2] * w[1] + aw[0],
            bw[2] * w[2] + k[0],
        )

    @wp.kernel
    def rodrigues_backward(
        v: wp.array(dtype=wp.vec3),
        grad: wp.array(dtype=wp.mat33),
        series_rad: float,
        out: wp.array(dtype=wp.vec3),
    ):
        # the gradient of rotations._Rodrigues.backward, entry by entry
        i = wp.tid()
        w = v[i]
        g = grad[i]
        t = wp.length(w)
        k, d = coefficients(t, series_rad)
        s = skew_part(g)
        gt = wp.transpose(g)
        # v crossed with G's rows, less v crossed with its columns (as columns)
        rows = wp.matrix_from_rows(wp.cross(w, g[0]), wp.cross(w, g[1]), wp.cross(w, g[2]))
        cols = wp.matrix_from_cols(wp.cross(w, gt[0]), wp.cross(w, gt[1]), wp.cross(w, gt[2]))
        m = rows - cols
        trace = g[0, 0] + g[1, 1] + g[2, 2]
        vgv = wp.dot(w, g * w)
        radial = d[0] * wp.dot(s, w) + d[1] * (vgv - t * t * trace)
        out[i] = radial * w + k[1] * s + k[2] * skew_part(m)

    return wp, rodrigues_forward, rodrigues_backward


def rodrigues(
    v: torch.Tensor, series_rad: float, grad: torch.Tensor | None = None
) -> torch.Tensor | None:
    """Rotation vectors v (N, 3) float32 CPU -> rotation matrices (N, 3, 3), or, given the
    loss's gradient (N, 3, 3) w.r.t. them, its gradient (N, 3) w.r.t. v: the formulas of
    :class:`flexgrasp.geometry.rotations._Rodrigues` (their series below ``series_rad``) in
    one kernel launch each way, where the torch version runs ~25 operations forward and ~40
    back. None where the kernels do not apply (not on the CPU, not float32, no Warp)."""
    if v.device.type != "cpu" or v.dtype != torch.float32:
        return None
    compiled = _rodrigues_kernels()
    if compiled is None:
        return None
    wp, forward_kernel, backward_kernel = compiled
    v = v.detach().contiguous()
    n = len(v)
    # one thread: ~100-200 instructions a row, ~1 ms for the paper's 500 bodies' 33 joints
    if grad is None:
        out = torch.empty(n, 3, 3)
        args = [array(wp, v, wp.vec3), float(series_rad), array(wp, out, wp.mat33)]
        launch_kernel(wp, forward_kernel, n, args)
        return out
    out = torch.empty(n, 3)
    grad = grad.detach().to(torch.float32).contiguous()
    args = [array(wp, v, wp.vec3), array(wp, grad, wp.mat33), float(series_rad)]
    launch_kernel(wp, backward_kernel, n, [*args, array(wp, out, wp.vec3)])
    return out


@functools.cache
def _gram_schmidt_kernels():
    """Forward and backward kernels of :func:`gram_schmidt`, or None without Warp."""
    wp = _warp()
    if wp is None:
        return None

    @wp.func
    def frame(x: wp.array2d(dtype=wp.float32), i: int):
        # the 6D layout (3, 2) row-major: the first column a, the second b
        a = wp.vec3(x[i, 0], x[i, 2], x[i, 4])
        b = wp.vec3(x[i, 1], x[i, 3], x[i, 5])
        n1 = wp.length(a)
        e1 = a / n1
        s = wp.dot(e1, b)
        u = b - s * e1
        n2 = wp.length(u)
        return e1, u / n2, b, s, n1, n2

    @wp.kernel
    def gram_schmidt_forward(x: wp.array2d(dtype=wp.float32), out: wp.array(dtype=wp.mat33)):
        i = wp.tid()
        e1, e2, _b, _s, _n1, _n2 = frame(x, i)
        out[i] = wp.matrix_from_cols(e1, e2, wp.cross(e1, e2))

    @wp.kernel
    def gram_schmidt_backward(
        x: wp.array2d(dtype=wp.float32),
        grad: wp.array(dtype=wp.mat33),
        out: wp.array2d(dtype=wp.float32),
    ):
        # back through e3 = e1 x e2, e2 = u / |u|, u = b - (e1 . b) e1, e1 = a / |a|
        i = wp.tid()
        e1, e2, b, s, n1, n2 = frame(x, i)
        g = grad[i]
        g1 = wp.vec3(g[0, 0], g[1, 0], g[2, 0])
        g2 = wp.vec3(g[0, 1], g[1, 1], g[2, 1])
        g3 = wp.vec3(g[0, 2], g[1, 2], g[2, 2])
        ge1 = g1 + wp.cross(e2, g3)
        ge2 = g2 + wp.cross(g3, e1)
        gu = (ge2 - wp.dot(ge2, e2) * e2) / n2
        gb = gu - wp.dot(gu, e1) * e1
        ge1 = ge1 - wp.dot(e1, gu) * b - s * gu
        ga = (ge1 - wp.dot(ge1, e1) * e1) / n1
        out[i, 0] = ga[0]
        out[i, 1] = gb[0]
        out[i, 2] = ga[1]
        out[i, 3] = gb[1]
        out[i, 4] = ga[2]
        out[i, 5] = gb[2]

    return wp, gram_schmidt_forward, gram_schmidt_backward


def gram_schmidt(x: torch.Tensor, grad: torch.Tensor | None = None) -> torch.Tensor | None:
    """6D rotations x (N, 6) float32 CPU (the first two columns, row-major (3, 2)) -> rotation
    matrices (N, 3, 3) whose columns are Gram-Schmidt's b1, b2 and b1 x b2 (as
    ``roma.special_gramschmidt``), or, given the loss's gradient (N, 3, 3) w.r.t. them, its
    gradient (N, 6) w.r.t. x: one kernel launch each way, where roma's composition runs ~12
    operations forward and ~25 back. None where the kernels do not apply (not on the CPU,
    not float32, no Warp)."""
    if x.device.type != "cpu" or x.dtype != torch.float32:
        return None
    compiled = _gram_schmidt_kernels()
    if compiled is None:
        return None
    wp, forward_kernel, backward_kernel = compiled
    x = x.detach().contiguous()
    n = len(x)
    if grad is None:
        out = torch.empty(n, 3, 3)
        launch_kernel(wp, forward_kernel, n, [array(wp, x), array(wp, out, wp.mat33)])
        return out
    out = torch.empty(n, 6)
    grad = grad.detach().to(torch.float32).contiguous()
    launch_kernel(wp, backward_kernel, n, [array(wp, x), array(wp, grad, wp.mat33), array(wp, out)])
    return out


#: Rows [lo, hi) of a CSR matrix (K, C) times a dense (C, N), row-major: each output row the
#: sum of the dense rows its entries name, scaled, in the entries' order (bitwise torch's MKL
#: product here; its kernel ran ~1.6 instructions a multiply-add, this loop over contiguous
#: columns vectorizes: anny's skinning at 128 bodies 7.6 -> 1.8 M, 0.84 -> 0.49 ms)
_CSR_SNIPPET = r"""
    const int* start = crow.data;
    const int* column = col.data;
    const float* value = val.data;
    const float* d = dense.data;
    float* o = out.data;
    for (int k = lo; k < hi; ++k) {
        float* row = o + (size_t)k * n;
        for (int c = 0; c < n; ++c) row[c] = 0.0f;
        for (int j = start[k]; j < start[k + 1]; ++j) {
            const float w = value[j];
            const float* src = d + (size_t)column[j] * n;
            for (int c = 0; c < n; ++c) row[c] += w * src[c];
        }
    }
"""


@functools.cache
def _csr_kernel():
    wp = _warp()
    if wp is None:
        return None

    @wp.func_native(_CSR_SNIPPET)
    def csr_rows(
        crow: wp.array(dtype=wp.int32),
        col: wp.array(dtype=wp.int32),
        val: wp.array(dtype=wp.float32),
        dense: wp.array(dtype=wp.float32),
        n: int,
        lo: int,
        hi: int,
        out: wp.array(dtype=wp.float32),
    ):
        """The snippet is the body."""

    @wp.kernel
    def csr_matmul_rows(
        crow: wp.array(dtype=wp.int32),
        col: wp.array(dtype=wp.int32),
        val: wp.array(dtype=wp.float32),
        dense: wp.array(dtype=wp.float32),
        n: int,
        lo: int,
        hi: int,
        out: wp.array(dtype=wp.float32),
    ):
        csr_rows(crow, col, val, dense, n, lo, hi, out)

    return wp, csr_matmul_rows


def csr_matmul(
    crow: torch.Tensor, col: torch.Tensor, val: torch.Tensor, dense: torch.Tensor
) -> torch.Tensor | None:
    """A CSR matrix (K, C), given as its row starts (K + 1,) and columns (nnz,) int32 and its
    values (nnz,) float32, times ``dense`` (C, N) float32 -> (K, N), on the CPU; the rows
    split over the cores from :data:`_CSR_SPLIT_WORK` multiply-adds. None where the kernel
    does not apply (not float32 CPU tensors, no Warp)."""
    if dense.device.type != "cpu" or dense.dtype != torch.float32 or dense.dim() != 2:
        return None
    compiled = _csr_kernel()
    if compiled is None:
        return None
    wp, kernel = compiled
    d = dense.contiguous()
    rows, n = len(crow) - 1, d.shape[1]
    out = torch.empty(rows, n, dtype=torch.float32)
    args = [array(wp, crow), array(wp, col), array(wp, val), array(wp, d.reshape(-1)), n]

    def launch(lo: int, hi: int) -> None:
        launch_kernel(wp, kernel, 1, [*args, lo, hi, array(wp, out.reshape(-1))])

    if rows and len(col) * n >= _CSR_SPLIT_WORK:
        _launch_split(launch, rows, min_items=64)
    elif rows:
        launch(0, rows)
    return out

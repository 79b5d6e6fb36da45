"""Rotation helpers shared by the models, priors, search and training (radians, right-handed,
matrices act on column vectors). roma does the conversions; what is here is what roma
does not name (the layouts of the 6D representations, rotations about a world axis, the
heading of a rotation, frames built around an approach direction) and the one conversion
the search runs at every step, axis-angle to matrix, as a single autograd node.
"""

from __future__ import annotations

import roma
import torch

from flexgrasp.geometry.warp_kernels import gram_schmidt, rodrigues, warp_available

# below this angle (radians) the Rodrigues coefficients come from their series, whose
# next terms are below float32's resolution there (the closed forms lose digits to cancellation)
_SERIES_RAD = 0.1


def _rodrigues_coefficients(theta: torch.Tensor, derivatives: bool = False):
    """(N,) angles -> cos, a = sin t / t and b = (1 - cos t) / t^2; with ``derivatives``
    instead da = a'(t) / t and db = b'(t) / t, the gradient's coefficients; each (N,)."""
    t2 = theta * theta
    t4 = t2 * t2
    small = theta < _SERIES_RAD
    safe = torch.where(small, torch.ones_like(theta), theta)
    sin, cos = torch.sin(theta), torch.cos(theta)
    s2 = safe * safe
    if derivatives:
        da = torch.where(small, -1 / 3 + t2 / 30 - t4 / 840, (safe * cos - sin) / (s2 * safe))
        db_closed = (safe * sin - 2 * (1 - cos)) / (s2 * s2)
        return da, torch.where(small, -1 / 12 + t2 / 180 - t4 / 6720, db_closed)
    a = torch.where(small, 1 - t2 / 6 + t4 / 120, sin / safe)
    b = torch.where(small, 0.5 - t2 / 24 + t4 / 720, (1 - cos) / s2)
    return cos, a, b


def _cross_matrix(w: torch.Tensor) -> torch.Tensor:
    """(N, 3) -> (N, 3, 3) [w]x, the matrix of x -> w x x."""
    x, y, z = w.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(-1, 3, 3)


#: flat (row-major) positions of M21, M02, M10 and of M12, M20, M01 in a 3x3 matrix
_SKEW_PLUS, _SKEW_MINUS = torch.tensor([7, 2, 3]), torch.tensor([5, 6, 1])


def _skew_part(m: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3) -> (N, 3) the contractions <M, [e_k]x>: (M21 - M12, M02 - M20, M10 - M01)."""
    f = m.reshape(-1, 9)
    # index_select with index tensors made once: a Python list as the index is converted and
    # dispatched as advanced indexing at every call (~12x slower at a step's sizes)
    plus, minus = _SKEW_PLUS.to(f.device), _SKEW_MINUS.to(f.device)
    return f.index_select(1, plus) - f.index_select(1, minus)


class _Rodrigues(torch.autograd.Function):
    """R = cos t I + a [v]x + b v v^T (t = |v|) for rotation vectors v (N, 3), with the
    gradient in closed form: one node in the autograd graph where the formula written out in
    torch operations is ~20 forward and ~30 backward nodes, a fixed cost of every search step
    (the search converts the body's joints, the approach and the fingers at each). Element-wise
    throughout: batched 3x3 products of a few hundred matrices are slow on two threads. On
    the CPU both ways are one Warp kernel each (:func:`warp_kernels.rodrigues`: 1,056 rotations
    forward and back 4.6 -> 0.7 M instructions); this torch version is the reference and the
    path elsewhere."""

    @staticmethod
    def forward(ctx, v: torch.Tensor) -> torch.Tensor:
        fused = rodrigues(v, _SERIES_RAD)  # one Warp kernel each way on the CPU
        ctx.fused = fused is not None
        if ctx.fused:
            ctx.save_for_backward(v)
            return fused
        theta = torch.linalg.vector_norm(v, dim=-1)
        cos, a, b = _rodrigues_coefficients(theta)
        r = (b[:, None] * v)[:, :, None] * v[:, None, :] + _cross_matrix(a[:, None] * v)
        r.diagonal(dim1=-2, dim2=-1).add_(cos[:, None])
        ctx.save_for_backward(v, theta, a, b)
        return r

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        # dR/dv_i = da v_i [v]x + a [e_i]x + db v_i [v]x^2 + b ([e_i]x [v]x + [v]x [e_i]x),
        # with [v]x^2 = v v^T - t^2 I, contracted with G = dL/dR term by term; the last is
        # <G [v]x^T + [v]x^T G, [e_i]x>, where [v]x^T G = -[v]x G crosses G's columns with v
        # and G [v]x^T = -G [v]x crosses v with its rows
        if ctx.fused:
            return rodrigues(ctx.saved_tensors[0], _SERIES_RAD, grad)
        v, theta, a, b = ctx.saved_tensors
        da, db = _rodrigues_coefficients(theta, derivatives=True)
        s = _skew_part(grad)
        m = torch.linalg.cross(v[:, None, :].expand_as(grad), grad, dim=2)
        m = m - torch.linalg.cross(v[:, :, None].expand_as(grad), grad, dim=1)
        trace = grad.diagonal(dim1=-2, dim2=-1).sum(-1)
        vgv = (v[:, :, None] * grad * v[:, None, :]).sum((1, 2))
        radial = da * (s * v).sum(-1) + db * (vgv - theta * theta * trace)
        return radial[:, None] * v + a[:, None] * s + b[:, None] * _skew_part(m)


def rotvec_to_rotmat(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 3, 3) rotation matrices, as
    ``roma.rotvec_to_rotmat`` (to float32 rounding), as one autograd node."""
    if rotvec.dim() == 2:  # no reshapes, no view nodes
        return _Rodrigues.apply(rotvec)
    flat = rotvec.reshape(-1, 3)
    return _Rodrigues.apply(flat).reshape(*rotvec.shape[:-1], 3, 3)


def as_rotmat(rot: torch.Tensor, rotvec_ndim: int) -> torch.Tensor:
    """Axis-angle (ndim == rotvec_ndim, last dim 3) or rotation matrices (one more dim,
    last two 3x3) -> rotation matrices. The explicit ndim resolves the (3, 3) ambiguity."""
    if rot.dim() == rotvec_ndim and rot.shape[-1] == 3:
        return rotvec_to_rotmat(rot)
    if rot.dim() == rotvec_ndim + 1 and rot.shape[-2:] == (3, 3):
        return rot
    raise ValueError(
        f"expected {rotvec_ndim}-d axis-angle (..., 3) or rotation matrices (..., 3, 3), "
        f"got shape {tuple(rot.shape)}"
    )


class _GramSchmidt(torch.autograd.Function):
    """roma.special_gramschmidt of (N, 6) float32 CPU rows as one Warp kernel each way
    (:func:`warp_kernels.gram_schmidt`): the grasp prior decodes 16 joints of every
    candidate at every search step."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x)
        return gram_schmidt(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return gram_schmidt(ctx.saved_tensors[0], grad)


def rot6d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) as VPoser and GrabNet lay it out (the first two columns, row-major (3, 2))
    -> (..., 3, 3) by Gram-Schmidt; the columns of the result are b1, b2, b1 x b2. On the
    CPU in float32 one Warp kernel each way; roma's elsewhere (the same formulas: a test
    compares them)."""
    if x.device.type == "cpu" and x.dtype == torch.float32 and warp_available():
        return _GramSchmidt.apply(x.reshape(-1, 6)).reshape(*x.shape[:-1], 3, 3)
    return roma.special_gramschmidt(x.reshape(*x.shape[:-1], 3, 2))


def rotmat_to_rot6d(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, row-major; inverse of
    :func:`rot6d_to_rotmat` on rotations."""
    return rot[..., :2].reshape(*rot.shape[:-2], 6)


def rotate_points(points: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """One point set (P, 3) rotated by each of B rotations (B, 3, 3) -> (B, P, 3), ``points
    @ rot[b]^T``, as one matrix product (P, 3) @ (3, B * 3): the batched product of the
    points broadcast to every rotation ran ~2x the instructions (the grasp prior's basis
    at every search step)."""
    b = len(rot)
    stacked = rot.transpose(1, 2).permute(1, 0, 2).reshape(3, b * 3)
    return (points @ stacked).view(len(points), b, 3).transpose(0, 1)


def axis_rotation(angle: torch.Tensor, axis: int) -> torch.Tensor:
    """(B,) radians -> (B, 3, 3) rotation about the world axis 0 (x), 1 (y) or 2 (z).

    Written out rather than through an axis-angle conversion: the entries are exactly
    cos and sin, which the search's seeded results depend on to the last bit."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    rows = [[zero, zero, zero] for _ in range(3)]
    rows[axis][axis] = one
    rows[i][i], rows[j][j], rows[i][j], rows[j][i] = c, c, -s, s
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


class _RotationZYX(torch.autograd.Function):
    """Rz(z) Ry(y) Rx(x) from (B,) angles, written out entry by entry, with its gradient in
    closed form: one autograd node where three :func:`axis_rotation` and two products are
    ~25 forward and ~25 backward nodes (the search orients every body this way each step)."""

    @staticmethod
    def _matrix(cz, sz, cy, sy, cx, sx) -> torch.Tensor:
        return torch.stack(
            [
                cz * cy,
                cz * sy * sx - sz * cx,
                cz * sy * cx + sz * sx,
                sz * cy,
                sz * sy * sx + cz * cx,
                sz * sy * cx - cz * sx,
                -sy,
                cy * sx,
                cy * cx,
            ],
            -1,
        ).reshape(*cz.shape, 3, 3)

    @staticmethod
    def forward(ctx, z: torch.Tensor, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        trig = (torch.cos(z), torch.sin(z), torch.cos(y), torch.sin(y), torch.cos(x), torch.sin(x))
        ctx.save_for_backward(*trig)
        return _RotationZYX._matrix(*trig)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        cz, sz, cy, sy, cx, sx = ctx.saved_tensors
        m = _RotationZYX._matrix
        # d/dt of (cos t, sin t) is (-sin t, cos t): each angle's derivative is the product
        # with that factor's entries swapped in, less what the factor's constant 1 adds
        # there (Rz's: the last row; Ry's: Rz e1 (Rx^T e1)^T; Rx's: the first column)
        dz = m(-sz, cz, cy, sy, cx, sx)
        dz[..., 2, :] = 0
        zero = torch.zeros_like(cz)
        rz_col = torch.stack([-sz, cz, zero], -1)
        rx_row = torch.stack([zero, cx, -sx], -1)
        dy = m(cz, sz, -sy, cy, cx, sx) - rz_col[..., :, None] * rx_row[..., None, :]
        dx = m(cz, sz, cy, sy, -sx, cx)
        dx[..., 0] = 0
        return tuple((grad * d).sum((-2, -1)) for d in (dz, dy, dx))


def rotation_zyx(z: torch.Tensor, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """(B,) radians about the world's z, y and x -> (B, 3, 3) Rz(z) Ry(y) Rx(x), as one
    autograd node (the angles broadcast against each other)."""
    if not z.shape == y.shape == x.shape:
        z, y, x = torch.broadcast_tensors(z, y, x)
    return _RotationZYX.apply(z, y, x)


def yaw_of(rot: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) -> (B,) the heading (radians about z) of each rotation."""
    return torch.atan2(rot[:, 1, 0] - rot[:, 0, 1], rot[:, 0, 0] + rot[:, 1, 1])


def approach_frames(directions: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """(B, 3) approach directions d, (B,) roll (radians) -> (B, 3, 3) rotations alpha with
    alpha e_z = d: the canonical frame in which a hand comes from +z."""
    d = torch.nn.functional.normalize(directions, dim=-1)
    helper = torch.where(
        d[:, :1].abs() < 0.9, torch.tensor([[1.0, 0, 0]]), torch.tensor([[0, 1.0, 0]])
    )
    e1 = torch.nn.functional.normalize(torch.linalg.cross(helper, d), dim=-1)
    e2 = torch.linalg.cross(d, e1)
    c, s = torch.cos(roll)[:, None], torch.sin(roll)[:, None]
    e1, e2 = c * e1 + s * e2, -s * e1 + c * e2
    return torch.stack([e1, e2, d], -1)


__all__ = [
    "approach_frames",
    "as_rotmat",
    "axis_rotation",
    "rot6d_to_rotmat",
    "rotate_points",
    "rotmat_to_rot6d",
    "rotation_zyx",
    "rotvec_to_rotmat",
    "yaw_of",
]

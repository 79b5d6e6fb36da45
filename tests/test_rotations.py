import math

import roma
import torch

from flexgrasp.geometry.rotations import rot6d_to_rotmat, rotvec_to_rotmat


def _rotvecs(angle: float, n: int = 64, dtype=torch.float64) -> torch.Tensor:
    gen = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen, dtype=dtype), dim=1)
    return axis * angle * (0.5 + torch.rand(n, 1, generator=gen, dtype=dtype))


def test_rotvec_to_rotmat_is_roma_s_and_its_gradient_is_exact():
    """Values as roma's; the closed-form gradient passes gradcheck on both sides of the
    series' threshold (0.1 rad), at zero and up to pi."""
    for angle in (0.0, 1e-6, 0.05, 0.09, 0.11, 1.0, 3.0):
        v = _rotvecs(angle)
        assert torch.allclose(rotvec_to_rotmat(v), roma.rotvec_to_rotmat(v), atol=1e-10)
        assert torch.autograd.gradcheck(rotvec_to_rotmat, (v[:8].requires_grad_(True),))
    v = _rotvecs(1.0).reshape(4, 16, 3)  # batch dims kept
    assert rotvec_to_rotmat(v).shape == (4, 16, 3, 3)


def test_rotvec_to_rotmat_in_float32_is_one_node_with_roma_s_gradient():
    v = _rotvecs(2.0, 500, torch.float32).requires_grad_(True)
    r = rotvec_to_rotmat(v)
    assert type(r.grad_fn).__name__ == "_RodriguesBackward"  # one node
    w = torch.randn(500, 3, 3, generator=torch.Generator().manual_seed(1))
    (r * w).sum().backward()
    ref = v.detach().double().requires_grad_(True)
    (roma.rotvec_to_rotmat(ref) * w.double()).sum().backward()
    assert (v.grad.double() - ref.grad).abs().max() < 1e-5
    rot = rotvec_to_rotmat(torch.tensor([0.0, 0.0, math.pi / 2]))
    assert torch.allclose(rot @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)


def test_rotation_zyx_is_the_product_of_the_axis_rotations_with_an_exact_gradient():
    from flexgrasp.geometry.rotations import axis_rotation, rotation_zyx

    gen = torch.Generator().manual_seed(0)
    z, y, x = (2 * torch.randn(16, dtype=torch.float64, generator=gen) for _ in range(3))
    ref = axis_rotation(z, 2) @ axis_rotation(y, 1) @ axis_rotation(x, 0)
    assert torch.allclose(rotation_zyx(z, y, x), ref, atol=1e-15)
    angles = tuple(a[:6].clone().requires_grad_(True) for a in (z, y, x))
    assert torch.autograd.gradcheck(rotation_zyx, angles)
    zero = torch.zeros(5, dtype=torch.float64)  # no yaw: Ry Rx exactly
    ry_rx = axis_rotation(y[:5], 1) @ axis_rotation(x[:5], 0)
    assert torch.equal(rotation_zyx(zero, y[:5], x[:5]), ry_rx)
    assert rotation_zyx(z[0], y[0], x[:4]).shape == (4, 3, 3)  # broadcast


def test_the_warp_kernels_give_the_torch_formulas(monkeypatch):
    """On the CPU in float32 the conversion and its gradient are Warp kernels: the same
    formulas as the torch reference, on both sides of the series' threshold."""
    import flexgrasp.geometry.rotations as rotations

    v = torch.cat([_rotvecs(a, 40, torch.float32) for a in (0.0, 1e-6, 0.05, 0.09, 0.11, 1.0, 3)])
    w = torch.randn(len(v), 3, 3, generator=torch.Generator().manual_seed(2))

    def value_and_grad():
        x = v.clone().requires_grad_(True)
        r = rotvec_to_rotmat(x)
        (r * w).sum().backward()
        return r.detach(), x.grad

    if rotations.rodrigues(v, rotations._SERIES_RAD) is None:
        import pytest

        pytest.skip("warp is not importable here")
    fused = value_and_grad()
    monkeypatch.setattr(rotations, "rodrigues", lambda v, series_rad, grad=None: None)
    reference = value_and_grad()
    assert (fused[0] - reference[0]).abs().max() < 1e-6
    assert (fused[1] - reference[1]).abs().max() < 1e-5


def test_the_gram_schmidt_kernels_give_roma_s_rotations_and_gradients():
    """On the CPU in float32 the 6D conversion and its gradient are Warp kernels: roma's
    special Gram-Schmidt to float32 rounding, including inputs far from a rotation's
    columns (unnormalized, nearly parallel)."""
    from flexgrasp.geometry.warp_kernels import warp_available

    if not warp_available():
        import pytest

        pytest.skip("warp is not importable here")
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(500, 6, generator=gen) * 3
    x[:50, 1::2] = x[:50, 0::2] + 0.05 * torch.randn(50, 3, generator=gen)  # b close to a
    w = torch.randn(500, 3, 3, generator=gen)
    got, want = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    r = rot6d_to_rotmat(got.reshape(50, 10, 6))
    assert r.shape == (50, 10, 3, 3)
    ref = roma.special_gramschmidt(want.reshape(-1, 3, 2))
    assert torch.allclose(r.reshape(-1, 3, 3), ref, atol=1e-6)
    well = r.reshape(-1, 3, 3)[50:]  # (nearly parallel columns lose orthogonality in float32)
    assert torch.allclose(well @ well.transpose(1, 2), torch.eye(3).expand_as(well), atol=1e-5)
    (r.reshape(-1, 3, 3) * w).sum().backward()
    (ref * w).sum().backward()
    scale = want.grad.abs().max()
    assert (got.grad - want.grad).abs().max() < 1e-5 * scale


def test_rotate_points_is_the_batched_product():
    from flexgrasp.geometry.rotations import rotate_points

    gen = torch.Generator().manual_seed(4)
    pts = torch.randn(64, 3, generator=gen)
    rot = rotvec_to_rotmat(torch.randn(9, 3, generator=gen)).requires_grad_(True)
    got = rotate_points(pts, rot)
    want = pts @ rot.transpose(1, 2)
    assert got.shape == (9, 64, 3)
    assert torch.allclose(got, want, atol=1e-6)
    w = torch.randn(9, 64, 3, generator=gen)
    (g_got,) = torch.autograd.grad((got * w).sum(), rot)
    (g_want,) = torch.autograd.grad((want * w).sum(), rot)
    assert torch.allclose(g_got, g_want, atol=1e-5)

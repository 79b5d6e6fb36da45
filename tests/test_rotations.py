import math

import roma
import torch

from flexgrasp.geometry.rotations import rotvec_to_rotmat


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

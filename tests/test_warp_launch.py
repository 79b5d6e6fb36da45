"""Warp launches through array descriptors and recorded launches (geometry/warp_launch.py)
against Warp's own wp.from_torch and wp.launch."""

import pytest
import torch

from flexgrasp.geometry import warp_launch
from flexgrasp.geometry.warp_kernels import _warp, tree_transforms, trilinear_value_grad


@pytest.fixture(scope="module")
def wp():
    wp = _warp()
    if wp is None:
        pytest.skip("warp is not importable here")
    return wp


def test_fast_path_is_taken_here(wp):
    # the machines this project runs on have a Warp whose launches the check accepts
    assert warp_launch.fast_launches(wp)


def test_replayed_launches_match_warp_launch(wp):
    kernel = warp_launch._check_kernel(wp)
    gen = torch.Generator().manual_seed(1)
    a, m = torch.randn(40, 3, generator=gen), torch.randn(40, 2, 3, 3, generator=gen)
    k = torch.randint(0, 5, (40,), generator=gen, dtype=torch.int32)
    for dim, offset, scale in ((40, 0, 0.5), (10, 30, -2.0), (25, 3, 1.5)):
        slow, fast = torch.full((40, 3), 7.0), torch.full((40, 3), 7.0)
        shift = wp.vec3(0.25, -1.0, 4.0)
        slow_args = [
            wp.from_torch(a, dtype=wp.vec3),
            wp.from_torch(m, dtype=wp.mat33),
            wp.from_torch(k),
            scale,
            shift,
            offset,
            wp.from_torch(slow, dtype=wp.vec3),
        ]
        wp.launch(kernel, dim=dim, inputs=slow_args, device="cpu")
        fast_args = [
            warp_launch.array(wp, a, wp.vec3),
            warp_launch.array(wp, m, wp.mat33),
            warp_launch.array(wp, k),
            scale,
            shift,
            offset,
            warp_launch.array(wp, fast, wp.vec3),
        ]
        warp_launch.launch(wp, kernel, dim, fast_args)
        assert torch.equal(slow, fast)
        assert (fast[:offset] == 7.0).all() and (fast[offset + dim :] == 7.0).all()


def test_strided_rows_are_described_by_their_strides(wp):
    kernel = warp_launch._check_kernel(wp)
    base = torch.randn(20, 3)
    a = base[::2]  # every other row: a stride of two vectors
    m = torch.eye(3).expand(10, 2, 3, 3).contiguous()
    k = torch.zeros(10, dtype=torch.int32)
    out = torch.zeros(10, 3)
    args = [
        warp_launch.array(wp, a, wp.vec3),
        warp_launch.array(wp, m, wp.mat33),
        warp_launch.array(wp, k),
        1.0,
        wp.vec3(0.0, 0.0, 0.0),
        0,
        warp_launch.array(wp, out, wp.vec3),
    ]
    warp_launch.launch(wp, kernel, 10, args)
    assert torch.equal(out, a)


def test_array_refuses_tensors_that_are_not_arrays_of_the_type(wp):
    with pytest.raises(TypeError, match="float32"):
        warp_launch.array(wp, torch.zeros(4, 3, dtype=torch.float64), wp.vec3)
    with pytest.raises(ValueError, match="last dimensions"):
        warp_launch.array(wp, torch.zeros(4, 2), wp.vec3)
    with pytest.raises(ValueError, match="contiguous"):
        warp_launch.array(wp, torch.zeros(3, 4).T, wp.vec3)  # a vector's values apart
    with pytest.raises(TypeError, match="int32"):
        warp_launch.array(wp, torch.zeros(4, dtype=torch.float32), wp.int32)


def test_the_documented_path_gives_the_same_kernels_results(wp, monkeypatch):
    gen = torch.Generator().manual_seed(2)
    values = torch.randn(6, 7, 8, generator=gen)
    points = torch.rand(300, 3, generator=gen) * 0.1 - 0.01
    local = torch.linalg.qr(torch.randn(5, 4, 3, 3, generator=gen)).Q.contiguous()
    parent = torch.tensor([0, 0, 1, 1], dtype=torch.int32)
    k_rot = torch.eye(3).expand(4, 3, 3).contiguous()
    k_t = torch.randn(4, 3, generator=gen)

    def run():
        return trilinear_value_grad(values, torch.zeros(3), 0.01, points), tree_transforms(
            local, parent, k_rot, k_t
        )

    fast = run()
    monkeypatch.setattr(warp_launch, "fast_launches", lambda wp: False)
    documented = run()
    for x, y in zip(fast, documented, strict=True):
        assert all(torch.equal(p, q) for p, q in zip(x, y, strict=True))


def test_a_replay_refuses_arrays_of_another_type_or_dimension(wp):
    kernel = warp_launch._check_kernel(wp)
    a, m = torch.zeros(4, 3), torch.zeros(4, 2, 3, 3)
    k, out = torch.zeros(4, dtype=torch.int32), torch.zeros(4, 3)

    def args(second):
        return [
            warp_launch.array(wp, a, wp.vec3),
            second,
            warp_launch.array(wp, k),
            1.0,
            wp.vec3(0.0, 0.0, 0.0),
            0,
            warp_launch.array(wp, out, wp.vec3),
        ]

    warp_launch.launch(wp, kernel, 4, args(warp_launch.array(wp, m, wp.mat33)))
    # Warp reads a descriptor as its parameter says: the wrong one must not reach the kernel
    with pytest.raises(TypeError, match="2D array of mat33"):
        warp_launch.launch(wp, kernel, 4, args(warp_launch.array(wp, a, wp.vec3)))
    with pytest.raises(TypeError, match="2D array of mat33"):
        warp_launch.launch(wp, kernel, 4, args(warp_launch.array(wp, m.reshape(4, 2, 9)[..., 0])))

import torch

from flexgrasp.geometry.vertex_major import PointGroups, take_rows, vertex_major


def _case(dtype=torch.float32):
    gen = torch.Generator().manual_seed(0)
    verts = torch.randn(5, 40, 3, generator=gen, dtype=dtype)  # (B, V, 3)
    group = torch.randint(0, 4, (40,), generator=gen)
    group[:4] = torch.arange(4)  # every group has a point
    weight = 1.0 / torch.bincount(group, minlength=4)[group].to(dtype)
    index = [torch.tensor([3, 3, 7]), torch.tensor([39]), torch.randperm(40, generator=gen)[:25]]
    return verts, group, weight, index


def test_rows_and_group_sums_match_plain_gathers_with_their_gradients():
    verts, group, weight, index = _case()
    verts.requires_grad_(True)
    sums, rows = take_rows(vertex_major(verts), PointGroups(group, weight, 4), index)
    # the reference: gathers along the second axis and per-group centroids
    ref_rows = [verts[:, i] for i in index]
    ref_sums = torch.stack([verts[:, group == g].mean(1) for g in range(4)], 1)
    torch.testing.assert_close(sums.transpose(0, 1), ref_sums)
    for r, ref in zip(rows, ref_rows, strict=True):
        torch.testing.assert_close(r.transpose(0, 1), ref)
    # a loss that reads some outputs (the second index set unused), against autograd's
    weights = [torch.randn(r.shape) for r in rows]
    w_sums = torch.randn(sums.shape)

    def loss(s, rs):
        return (s * w_sums).sum() + (rs[0] * weights[0]).sum() + (rs[2] ** 2 * weights[2]).sum()

    (grad,) = torch.autograd.grad(loss(sums, rows), verts)
    ref = [r.transpose(0, 1) for r in ref_rows]
    (ref_grad,) = torch.autograd.grad(loss(ref_sums.transpose(0, 1), ref), verts)
    torch.testing.assert_close(grad, ref_grad)


def test_gradient_through_the_rows_alone_and_gradcheck():
    verts, group, weight, index = _case(torch.float64)
    points = vertex_major(verts).requires_grad_(True)
    _, rows = take_rows(points, PointGroups(group, weight, 4), index)
    (grad,) = torch.autograd.grad(rows[1].sum(), points)
    assert grad[39].eq(1).all() and grad[:39].eq(0).all()

    def f(p):
        sums, rs = take_rows(p, PointGroups(group, weight, 4), index)
        return sums, *rs

    assert torch.autograd.gradcheck(f, (points,))


def test_vertex_major_is_a_view_of_a_vertex_major_tensor():
    stored = torch.randn(40, 5, 3)
    assert vertex_major(stored.transpose(0, 1)).data_ptr() == stored.data_ptr()
    copied = vertex_major(torch.randn(5, 40, 3))
    assert copied.is_contiguous() and copied.shape == (40, 5, 3)

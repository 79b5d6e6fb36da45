"""Points of many bodies in vertex-major order (V, B, 3), and the rows the search reads of them.

The skinning GEMM writes a batch of bodies as (V, B, 3): one row of B * 3 floats per vertex.
In that layout gathering vertices copies whole rows, ~10x faster than gathering along the
second axis of (B, V, 3) (500 bodies, 1,100 rows: 0.7 against 7.7 ms), and a group's sum
(segment centroids) is a sparse product over the rows. :func:`take_rows` gathers several
index sets and the group sums at once, so that the backward pass writes the points' gradient
once (a gather of the sums' gradient, then an index_add per set) instead of a zero-filled
(B, V, 3) buffer per gather and a sum of them (the search's step spent ~10 % of its time
there).
"""

from __future__ import annotations

import warnings

import torch


def vertex_major(vertices: torch.Tensor) -> torch.Tensor:
    """(B, V, 3) -> (V, B, 3) contiguous: a view where the model wrote the vertices
    vertex-major (anny's skinning), else a copy."""
    return vertices.transpose(0, 1).contiguous()


class PointGroups:
    """Each of V points in one of ``count`` groups, with a weight: the weighted sum of each
    group's points (weights 1 / the group's size: centroids). The sums are a product with a
    (count, V) CSR matrix (2-thread CPU, 500 bodies: 0.5-2 ms, against 2.5-5 ms dense and
    8 ms for ``index_add_`` into 14 rows); their gradient is a gather of rows.

    group: (V,) long in [0, count); weight: (V,) float."""

    def __init__(self, group: torch.Tensor, weight: torch.Tensor, count: int):
        self.group, self.weight, self.count = group, weight, count
        dense = weight.new_zeros(count, len(group))
        dense[group, torch.arange(len(group), device=group.device)] = weight
        with warnings.catch_warnings():  # "sparse CSR support is in beta"
            warnings.simplefilter("ignore", UserWarning)
            self.matrix = dense.to_sparse_csr()


class _TakeRows(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points, groups: PointGroups, *index):
        ctx.set_materialize_grads(False)
        ctx.save_for_backward(*index)
        ctx.groups, ctx.points_shape = groups, points.shape
        flat = points.reshape(points.shape[0], -1)
        sums = (groups.matrix @ flat).view(groups.count, *points.shape[1:])
        return (sums, *(points.index_select(0, i) for i in index))

    @staticmethod
    def backward(ctx, grad_sums, *grads):
        index, groups, shape = ctx.saved_tensors, ctx.groups, ctx.points_shape
        given = [g for g in grads if g is not None]
        if grad_sums is not None:
            flat = grad_sums.reshape(groups.count, -1)
            out = (flat.index_select(0, groups.group) * groups.weight[:, None]).view(shape)
        elif given:
            out = given[0].new_zeros(shape)
        else:  # no output was read
            return (None, None, *(None for _ in index))
        for i, g in zip(index, grads, strict=True):
            if g is not None:
                out.index_add_(0, i, g)
        return (out, None, *(None for _ in index))


def take_rows(
    points: torch.Tensor, groups: PointGroups, index: list[torch.Tensor]
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The groups' weighted sums of the points, and ``points[i]`` for each index set;
    differentiable w.r.t. ``points``, with one gradient buffer.

    points: (V, B, 3) vertex-major; index: long tensors (n_i,) of rows.
    -> (groups.count, B, 3), [(n_i, B, 3), ...]."""
    sums, *rows = _TakeRows.apply(points, groups, *index)
    return sums, rows


__all__ = ["PointGroups", "take_rows", "vertex_major"]

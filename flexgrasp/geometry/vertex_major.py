"""Points of many bodies in vertex-major order (V, B, 3), and the rows the search reads of them.

The skinning GEMM writes a batch of bodies as (V, B, 3): one row of B * 3 floats per vertex.
In that layout gathering vertices copies whole rows, ~10x faster than gathering along the
second axis of (B, V, 3) (500 bodies, 1,100 rows: 0.7 against 7.7 ms), and so does summing
rows into groups (segment centroids). :func:`take_rows` gathers several index sets and the
group sums at once, so that the backward pass writes the points' gradient once (a gather of
the sums' gradient, then an index_add per set) instead of a zero-filled (B, V, 3) buffer per
gather and a sum of them (the search's step spent ~10 % of its time there).
"""

from __future__ import annotations

import torch


def vertex_major(vertices: torch.Tensor) -> torch.Tensor:
    """(B, V, 3) -> (V, B, 3) contiguous: a view where the model wrote the vertices
    vertex-major (anny's skinning), else a copy."""
    return vertices.transpose(0, 1).contiguous()


class _TakeRows(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points, group, weight, groups: int, *index):
        ctx.set_materialize_grads(False)
        ctx.save_for_backward(group, weight, *index)
        ctx.points_shape = points.shape
        flat = points.reshape(points.shape[0], -1)
        sums = flat.new_zeros(groups, flat.shape[1]).index_add_(0, group, flat * weight[:, None])
        return (sums.view(groups, *points.shape[1:]), *(points.index_select(0, i) for i in index))

    @staticmethod
    def backward(ctx, grad_sums, *grads):
        group, weight, *index = ctx.saved_tensors
        shape = ctx.points_shape
        given = [g for g in grads if g is not None]
        if grad_sums is not None:
            flat = grad_sums.reshape(grad_sums.shape[0], -1)
            out = (flat.index_select(0, group) * weight[:, None]).view(shape)
        elif given:
            out = given[0].new_zeros(shape)
        else:  # no output was read
            return (None, None, None, None, *(None for _ in index))
        for i, g in zip(index, grads, strict=True):
            if g is not None:
                out.index_add_(0, i, g)
        return (out, None, None, None, *(None for _ in index))


def take_rows(
    points: torch.Tensor,
    group: torch.Tensor,
    weight: torch.Tensor,
    groups: int,
    index: list[torch.Tensor],
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Weighted sums of the points by group, and ``points[i]`` for each index set;
    differentiable w.r.t. ``points``, with one gradient buffer.

    points: (V, B, 3) vertex-major; group: (V,) long, the group in [0, groups) of each point
    (e.g. its body segment); weight: (V,) its weight in that sum (1 / the group's size: the
    centroids); index: long tensors (n_i,) of rows. -> (groups, B, 3), [(n_i, B, 3), ...]."""
    sums, *rows = _TakeRows.apply(points, group, weight, groups, *index)
    return sums, rows


__all__ = ["take_rows", "vertex_major"]

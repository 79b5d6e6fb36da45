"""Vertex normals of posed meshes, differentiable (the finishing step's object-side term)."""

from __future__ import annotations

import torch


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Unit normals (B, V, 3) of meshes (B, V, 3) with triangles faces (F, 3): the area-weighted
    sum of the face normals around each vertex. Outward where the faces wind counter-clockwise
    seen from outside (trimesh's convention, and anny's and MANO's meshes)."""
    a, b, c = (vertices[:, faces[:, k]] for k in range(3))
    face_normals = torch.cross(b - a, c - a, dim=-1)  # length: twice the triangle's area
    summed = torch.zeros_like(vertices)
    for k in range(3):
        summed = summed.index_add(1, faces[:, k], face_normals)
    return torch.nn.functional.normalize(summed, dim=-1)


def incident_faces(faces: torch.Tensor, num_vertices: int) -> torch.Tensor:
    """(V, D) the faces (F, 3) around each vertex, padded with -1: first those where the
    vertex is the first corner, then the second, then the third, each in the mesh's order (the
    order in which :func:`vertex_normals` sums their normals)."""
    f = faces.long().cpu()
    corner_vertex = f.T.reshape(-1)  # corner k of face j at k * F + j: the summation order
    order = torch.argsort(corner_vertex, stable=True)
    counts = torch.bincount(corner_vertex, minlength=num_vertices)
    table = torch.full((num_vertices, max(int(counts.max()), 1)), -1, dtype=torch.long)
    starts = torch.cumsum(counts, 0) - counts
    vertex = corner_vertex[order]
    slot = torch.arange(len(order)) - starts[vertex]
    table[vertex, slot] = order % len(f)
    return table.to(faces.device)


def vertex_normals_at(
    vertices: torch.Tensor,
    faces: torch.Tensor,
    incident: torch.Tensor,
    mesh: torch.Tensor,
    vertex: torch.Tensor,
) -> torch.Tensor:
    """The unit normals (P, 3) that :func:`vertex_normals` gives at the P vertices
    ``vertex`` of the meshes ``mesh`` (both (P,) indices into vertices (B, V, 3)), from
    their own faces alone (``incident``: :func:`incident_faces`), where the whole batch's
    normals computed every face of every mesh to read a few vertices (the finishing step
    reads the hand vertices nearest the object)."""
    around = incident[vertex]  # (P, D)
    real = around >= 0
    corners = faces[around.clamp(min=0)]  # (P, D, 3) vertex ids
    # rows of the vertex-major (V * B, 3) layout: a view where the meshes come from a model's
    # skinning product, and index_select's gradient is an index_add
    rows = vertices.transpose(0, 1).reshape(-1, 3)
    at = rows.index_select(0, (corners * len(vertices) + mesh[:, None, None]).reshape(-1))
    a, b, c = at.reshape(*corners.shape, 3).unbind(2)  # each (P, D, 3)
    face_normals = torch.cross(b - a, c - a, dim=-1) * real[..., None]
    return torch.nn.functional.normalize(face_normals.sum(1), dim=-1)


__all__ = ["incident_faces", "vertex_normals", "vertex_normals_at"]

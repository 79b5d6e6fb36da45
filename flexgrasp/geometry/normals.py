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


__all__ = ["vertex_normals"]

"""Vertex normals of posed meshes (geometry/normals.py)."""

import numpy as np
import torch
import trimesh

from flexgrasp.geometry.normals import incident_faces, vertex_normals, vertex_normals_at


def test_vertex_normals_point_out_of_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    v = torch.tensor(sphere.vertices, dtype=torch.float32)[None]
    n = vertex_normals(v, torch.tensor(sphere.faces))[0]
    assert ((n * v[0]).sum(-1) / v[0].norm(dim=-1) > 0.999).all()  # within ~2.5 degrees


def test_incident_faces_lists_each_vertex_faces_in_summation_order():
    faces = torch.tensor([[0, 1, 2], [2, 1, 3], [3, 0, 2]])
    table = incident_faces(faces, 5)
    # vertex 2: corner 2 of face 0, corner 0 of face 1, corner 2 of face 2 -> first corners
    # first: face 1, then faces 0 and 2 (corner 2, in the mesh's order)
    assert table[2].tolist() == [1, 0, 2]
    assert table[0].tolist()[:2] == [0, 2] and table[4].tolist() == [-1, -1, -1]


def test_normals_at_some_vertices_are_those_of_all_vertices():
    rng = np.random.default_rng(0)
    mesh = trimesh.creation.icosphere(subdivisions=2)
    faces = torch.tensor(mesh.faces)
    verts = torch.tensor(mesh.vertices, dtype=torch.float32)[None].repeat(4, 1, 1)
    verts = verts + 0.02 * torch.tensor(rng.normal(size=verts.shape), dtype=torch.float32)
    which = torch.tensor(rng.integers(0, 4, 200))
    vertex = torch.tensor(rng.integers(0, verts.shape[1], 200))
    # vertex-major rows, as a body model's skinning product lays them out
    for layout in (verts, verts.transpose(0, 1).contiguous().transpose(0, 1)):
        layout = layout.clone().requires_grad_()
        at = vertex_normals_at(layout, faces, incident_faces(faces, verts.shape[1]), which, vertex)
        full = vertex_normals(layout, faces)[which, vertex]
        assert torch.allclose(at, full, atol=1e-6)
        (g_at,) = torch.autograd.grad(at.sum(), layout)
        (g_full,) = torch.autograd.grad(full.sum(), layout)
        assert torch.allclose(g_at, g_full, atol=1e-5)

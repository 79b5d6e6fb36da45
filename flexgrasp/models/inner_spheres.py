"""Spheres inside a body mesh that move with it: a coarse volume for obstacle queries.

Why: a vertex's signed distance cannot see a board that passes *through* a body part. A
2 cm board through a head or a foot has the part's vertices on both of its faces and inside
it, where the nearest face (and so the gradient) points up for half of them and down for the
other half: the obstacle term's pushes cancel, and the part stays in the board. A sphere
inside the part has one centre: a board that cuts the sphere is closer to that centre than
its radius, and the distance's gradient at the centre points the whole way out, one way.

Each sphere is a chord's midpoint: the centre of the chord from a surface vertex straight in
(along its inward normal) to the vertex where that line leaves the same body segment, so that
the posed centre is the mean of two posed vertices and follows the part without its joint
frames. Its radius is the rest centre's distance to the surface, less a margin: the
sphere stays inside the skin, so a body clear of the obstacles costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import torch

from flexgrasp.geometry.normals import vertex_normals
from flexgrasp.geometry.sampling import farthest_point_sampling


@dataclass
class InnerSpheres:
    """S spheres inside a body: centre = the mean of the two vertices ``pairs`` (S, 2) (body
    vertex ids), radius ``radii`` (S,) metres."""

    pairs: np.ndarray
    radii: np.ndarray

    def __len__(self) -> int:
        return len(self.radii)

    def centres(self, vertices: np.ndarray) -> np.ndarray:
        """(..., V, 3) body vertices -> (..., S, 3) sphere centres."""
        return chord_midpoints(vertices, self.pairs)


def chord_midpoints(
    vertices: np.ndarray | torch.Tensor, pairs: np.ndarray | torch.Tensor
) -> np.ndarray | torch.Tensor:
    """(..., V, 3) points (NumPy or torch) and (S, 2) index pairs into V -> (..., S, 3) the
    pairs' midpoints: the spheres' centres, wherever the vertices are indexed from."""
    return 0.5 * (vertices[..., pairs[:, 0], :] + vertices[..., pairs[:, 1], :])


def inner_spheres(
    vertices: np.ndarray,
    faces: np.ndarray,
    segment_of_vertex: np.ndarray,
    samples: int = 2000,
    min_radius_m: float = 0.015,
    skin_margin_m: float = 0.003,
    ray_width_m: float = 0.008,
    overlap: float = 0.6,
) -> InnerSpheres:
    """Spheres inside the rest mesh ``vertices`` (V, 3) m, ``faces`` (F, 3), from chords of
    ``samples`` surface vertices spread by farthest point sampling (module docstring).

    A chord ends at the nearest vertex of the same segment (``segment_of_vertex`` (V,)) within
    ``ray_width_m`` of the inward line whose normal faces along it (the far side of the
    part). Spheres whose centre lies outside the mesh (winding number below 1/2) or whose
    radius is under ``min_radius_m`` (fingers, the rim of the ears) are dropped; then, largest
    first, a sphere is kept unless its centre lies within ``overlap`` times the larger radius
    of one already kept (a thigh is a few spheres, not hundreds)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    segment_of_vertex = np.asarray(segment_of_vertex)
    normals = vertex_normals(torch.as_tensor(vertices)[None], torch.as_tensor(faces))[0]
    inward = -normals.numpy()
    sources = farthest_point_sampling(vertices, min(samples, len(vertices)))
    by_segment = {
        int(s): np.flatnonzero(segment_of_vertex == s) for s in np.unique(segment_of_vertex)
    }
    pairs = []
    for v in sources:
        same = by_segment[int(segment_of_vertex[v])]
        d = inward[v]
        rel = vertices[same] - vertices[v]
        along = rel @ d
        across = np.linalg.norm(rel - along[:, None] * d, axis=1)
        far_side = (along > 2 * min_radius_m) & (across < ray_width_m) & (inward[same] @ d < -0.3)
        if far_side.any():
            pairs.append((int(v), int(same[far_side][np.argmin(along[far_side])])))
    if not pairs:
        return InnerSpheres(np.zeros((0, 2), dtype=np.int64), np.zeros(0))
    pairs = np.asarray(pairs, dtype=np.int64)
    centres = chord_midpoints(vertices, pairs)
    radii = np.sqrt(igl.point_mesh_squared_distance(centres, vertices, faces)[0]) - skin_margin_m
    inside = igl.winding_number(vertices, faces, centres) > 0.5
    usable = np.flatnonzero(inside & (radii >= min_radius_m))
    kept: list[int] = []
    for i in usable[np.argsort(-radii[usable], kind="stable")]:
        if kept:
            apart = np.linalg.norm(centres[kept] - centres[i], axis=1)
            if (apart < overlap * np.maximum(radii[kept], radii[i])).any():
                continue
        kept.append(int(i))
    kept_ids = np.asarray(kept, dtype=np.int64)
    return InnerSpheres(pairs[kept_ids], radii[kept_ids])

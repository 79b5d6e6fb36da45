import igl
import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from flexgrasp.models.inner_spheres import inner_spheres


def test_a_capsule_is_a_chain_of_spheres_on_its_axis():
    """A 40 cm long, 5 cm thick capsule (one segment): its spheres sit on the axis, inside
    the skin, and reach from one end to the other."""
    capsule = trimesh.creation.capsule(height=0.4, radius=0.05, count=[32, 32])
    vertices, faces = trimesh.remesh.subdivide_to_size(capsule.vertices, capsule.faces, 0.01)
    spheres = inner_spheres(vertices, faces, np.zeros(len(vertices)))
    centres = spheres.centres(vertices)
    assert 4 <= len(spheres) <= 40
    assert np.abs(centres[:, :2]).max() < 0.01  # on the axis (z)
    assert (spheres.radii <= 0.05 - 0.002).all()  # inside the skin, by the margin
    assert spheres.radii.max() > 0.04
    assert centres[:, 2].min() < -0.12 and centres[:, 2].max() > 0.12


def test_a_bodys_spheres_stay_inside_it_when_it_moves(anny_body):
    """Every sphere of anny's rest body is inside its skin; posed (random limited poses), the
    centres (means of two posed vertices) are still inside and the spheres still almost
    wholly: what the obstacle term adds costs nothing for a body clear of the obstacles."""
    spheres = anny_body.inner_spheres
    with torch.no_grad():
        rest = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].numpy()
        gen = torch.Generator().manual_seed(0)
        posed = anny_body(anny_body.limits.sample(3, gen) * 0.5).vertices.numpy()
    faces = np.asarray(anny_body.faces)
    assert 100 <= len(spheres) <= 300
    segments = anny_body.skeleton.segment_of_vertex[spheres.pairs]
    assert (segments[:, 0] == segments[:, 1]).all()  # a chord within one body part
    assert len(np.unique(segments)) >= 12  # head, trunk, every limb
    depth = cKDTree(rest).query(spheres.centres(rest))[0]
    assert (spheres.radii < depth).all()
    for verts in posed:
        centres = spheres.centres(verts)
        assert (igl.winding_number(verts.astype(np.float64), faces, centres) > 0.5).mean() > 0.98
        # by bent joints a few poke out (4 % by more than 5 mm over 20 poses, up to 5.4 % in
        # one of these three on one machine): most stay wholly inside
        out = spheres.radii - cKDTree(verts).query(centres)[0]
        assert np.quantile(out, 0.9) < 0.001 and np.mean(out > 0.005) < 0.08

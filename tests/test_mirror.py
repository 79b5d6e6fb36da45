"""Left from right: the mirror of anny's body and hand, and the mirrored grasp prior."""

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from flexgrasp.models.joint_limits import JointLimits
from flexgrasp.models.mirror import (
    MirroredHand,
    mirror_name,
    mirror_permutation,
    mirror_points,
    mirror_pose,
    mirror_rotmat,
    mirror_rotvec,
)


def test_names_rotations_and_points():
    assert mirror_name("wrist.R") == "wrist.L" and mirror_name("left_wrist") == "right_wrist"
    assert mirror_name("spine01") == "spine01"
    assert mirror_permutation(["a.L", "spine", "a.R"]).tolist() == [2, 1, 0]
    with pytest.raises(ValueError, match="partner"):
        mirror_permutation(["a.L"])
    import roma

    rv = torch.tensor([[0.3, -0.5, 0.7]])
    assert torch.allclose(
        roma.rotvec_to_rotmat(mirror_rotvec(rv)),
        mirror_rotmat(roma.rotvec_to_rotmat(rv)),
        atol=1e-6,
    )
    p = torch.tensor([[1.0, 2.0, 3.0]])
    assert mirror_points(p, plane_x=0.5).tolist() == [[0.0, 2.0, 3.0]]


@pytest.fixture(scope="module")
def vertex_mirror(anny_body):
    """For each body vertex, the vertex at its mirror image in the rest pose."""
    with torch.no_grad():
        rest = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices[0].double()
    dist, idx = cKDTree(rest.numpy()).query(mirror_points(rest).numpy())
    return dist, idx


def test_the_anny_body_is_its_own_mirror_image(anny_body, vertex_mirror):
    dist, _ = vertex_mirror
    assert dist.max() < 5e-4  # metres: the rest mesh is symmetric to 0.3 mm
    # every bone has its partner, with the partner's parent
    labels = anny_body.layer.bone_labels
    perm = mirror_permutation(labels)
    parents = anny_body.layer.bone_parents
    assert all(parents[perm[b]] == (perm[parents[b]] if parents[b] >= 0 else -1) for b in perm)


def test_a_mirrored_pose_poses_the_reflected_body(anny_body, vertex_mirror):
    _, idx = vertex_mirror
    gen = torch.Generator().manual_seed(0)
    pose = 0.4 * torch.randn(3, anny_body.num_body_joints, 3, generator=gen)
    fingers = 0.3 * torch.randn(3, len(anny_body.hand_joint_names), 3, generator=gen)
    orient = 0.5 * torch.randn(3, 3, generator=gen)
    transl = torch.randn(3, 3, generator=gen)
    with torch.no_grad():
        right = anny_body(pose, orient, transl, right_hand_pose=fingers).vertices
        names = anny_body.body_joint_names
        left = anny_body(
            mirror_pose(pose, names, anny_body.mirror_frames(names)),
            mirror_rotvec(orient),
            mirror_points(transl),
            left_hand_pose=mirror_rotvec(fingers),
        ).vertices
        plain = anny_body(mirror_pose(pose, names), mirror_rotvec(orient), mirror_points(transl))
    err = (mirror_points(right)[:, idx] - left).norm(dim=-1)
    assert err.max() < 3e-3 and err.mean() < 5e-4  # the rest pose's own asymmetry: ~2 mm
    # the neck's frames are not mirror images: (x, -y, -z) alone puts the head a cm off
    assert (mirror_points(right)[:, idx] - plain.vertices).norm(dim=-1).max() > 5e-3


def test_the_mirrored_hand_is_the_reflected_right_hand(anny_hand):
    left = MirroredHand(anny_hand)
    gen = torch.Generator().manual_seed(1)
    pose = 0.3 * torch.randn(2, anny_hand.num_joints, 3, generator=gen)
    import roma

    orient = roma.rotvec_to_rotmat(torch.randn(2, 3, generator=gen))
    transl = torch.randn(2, 3, generator=gen)
    with torch.no_grad():
        right = anny_hand(pose, orient, transl).vertices
        mirrored = left(mirror_rotvec(pose), mirror_rotmat(orient), mirror_points(transl)).vertices
    assert torch.allclose(mirrored, mirror_points(right), atol=1e-5)
    assert (left.faces == anny_hand.faces[:, ::-1]).all()
    # the mirrored limits are anny's own left-hand limits
    own = JointLimits.for_anny(left.joint_names)
    assert torch.allclose(left.limits.lower, own.lower) and torch.allclose(
        left.limits.upper, own.upper
    )


@pytest.fixture(scope="module")
def grasp_prior(anny_hand):
    from flexgrasp.data import GRASP_PRIOR_FILE
    from flexgrasp.priors.grabnet import load_grasp_prior

    return load_grasp_prior(GRASP_PRIOR_FILE, anny_hand)


def test_a_left_grasp_of_a_mug_is_a_left_hand_on_it(grasp_prior):
    from flexgrasp.data.objects import load_object
    from flexgrasp.geometry.rotations import approach_frames
    from flexgrasp.geometry.sdf import ExactSDF
    from flexgrasp.priors.mirror import MirroredGraspPrior

    mug = load_object("mug")
    mug.apply_translation([0.3, 0.0, 1.0])  # on the body's left (+x)
    left = MirroredGraspPrior(grasp_prior)
    code = left.prepare(mug.vertices, mug.faces)
    gen = torch.Generator().manual_seed(0)
    d = torch.tensor([[1.0, 0.0, 0.0]] * 4)  # from +x: the palm faces -x
    alpha = approach_frames(d, torch.rand(4, generator=gen) * 6.28)
    z = torch.randn(4, left.latent_dim, generator=gen)
    with torch.no_grad():
        g = left.decode(z, alpha, code)
        posed = left.hand(g.hand_rotmat, g.global_orient, g.transl).vertices
    assert torch.allclose(posed, g.vertices, atol=1e-5)  # the grasp is the left hand's pose
    sd = ExactSDF([mug], margin_m=0.0).query(g.vertices.reshape(-1, 3).numpy().astype(np.float64))
    sd = sd[0].reshape(4, -1)
    assert (sd.min(1) < 0.005).all()  # each hand touches the mug
    assert (sd.min(1) > -0.01).all()  # without cutting deep into it
    # and the thumb is on the other side than a right hand's: a left hand
    right = grasp_prior.decode(z, alpha, grasp_prior.prepare(mug.vertices, mug.faces))
    assert not torch.allclose(right.vertices, g.vertices, atol=1e-3)

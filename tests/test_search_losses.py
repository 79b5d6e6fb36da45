"""The FLEX loss terms on constructed cases with the real anny body."""

import math

import numpy as np
import pytest
import torch
import trimesh

from flexgrasp.geometry.sdf import ExactSDF, SDFGrid
from flexgrasp.search.losses import (
    gaze_loss,
    hand_match_loss,
    obstacle_connectivity_loss,
    obstacle_intersection_loss,
)


@pytest.fixture(scope="module")
def standing(anny_body):
    """The A-pose body standing on the floor, all vertices (1, V, 3)."""
    with torch.no_grad():
        v = anny_body(torch.zeros(1, anny_body.num_body_joints, 3)).vertices
    return v - torch.tensor([0.0, 0.0, float(v[0, :, 2].min())])


def _slab_sd(center) -> SDFGrid:
    slab = trimesh.creation.box(extents=[2.0, 2.0, 0.05])
    slab.apply_translation(center)
    return SDFGrid.from_exact(ExactSDF([slab], margin_m=0.005), voxel_m=0.02)


def test_hand_match_is_the_weighted_mean_distance():
    a = torch.zeros(2, 4, 3)
    b = a.clone()
    b[0, :, 0] = 0.01  # 1 cm everywhere
    b[1, 0, 2] = 0.04  # 4 cm on the (x3) first vertex only
    w = torch.tensor([3.0, 1.0, 1.0, 1.0])
    loss = hand_match_loss(a, b, w)
    assert torch.allclose(loss, torch.tensor([0.01, 3 * 0.04 / 6]))


def test_body_through_a_slab_is_disconnected_and_intersecting(anny_body, standing):
    coarse = anny_body.vertex_sets.subsampled
    ids = torch.as_tensor(coarse.vertex_ids)
    through = _slab_sd([0.0, 0.0, 1.0])(standing)  # a table top cutting the torso
    beside = _slab_sd([0.0, 0.0, 2.2])(standing)  # the same slab above the head
    assert float(obstacle_intersection_loss(through)) > 1e-4
    assert float(obstacle_intersection_loss(beside)) == 0.0
    conn_through = obstacle_connectivity_loss(through[:, ids], coarse.edges)
    conn_beside = obstacle_connectivity_loss(beside[:, ids], coarse.edges)
    assert float(conn_through) > 1e-3
    assert float(conn_beside) == 0.0


def test_connectivity_penalizes_the_smaller_part_by_its_distance():
    # a chain of 5 vertices, the middle one inside: {0, 1} and {3, 4} split; the largest
    # (first by ties) stays, the other is penalized by its distances
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    sd = torch.tensor([[0.1, 0.2, -0.05, 0.3, 0.4, 0.5]], requires_grad=True)
    loss = obstacle_connectivity_loss(sd, edges)
    assert torch.allclose(loss, torch.tensor([(0.1 + 0.2) / 6]))
    loss.sum().backward()
    assert sd.grad[0, 0] > 0 and sd.grad[0, 3] == 0  # pushes the cut-off part to the obstacle


def test_gaze_loss_is_the_angle_to_the_target():
    back = torch.zeros(3, 3)
    front = torch.tensor([[0.0, -1.0, 0.0]] * 3)
    targets = torch.tensor([[0.0, -2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    angle = gaze_loss(back, front, targets)
    assert torch.allclose(angle, torch.tensor([0.0, math.pi / 2, math.pi]), atol=2e-3)


def test_gaze_of_a_body_looking_at_and_away(anny_body, standing):
    vs = anny_body.vertex_sets
    back, front = standing[:, vs.head_back], standing[:, vs.head_front]
    ahead = front + torch.tensor([0.0, -1.0, 0.0])  # the body faces -y
    behind = back + torch.tensor([0.0, 1.0, 0.0])
    assert float(gaze_loss(back, front, ahead[0])) < 0.2
    assert float(gaze_loss(back, front, behind[0])) > math.pi - 0.2


def test_balance_loss_is_the_distance_outside_the_support():
    from flexgrasp.search.losses import balance_loss

    # a 40 x 20 cm rectangle of floor contacts and one point in the air
    feet = torch.tensor([[0.0, 0, 0], [0.4, 0, 0], [0.0, 0.2, 0], [0.4, 0.2, 0], [0.2, 0.1, 1.0]])
    points = feet.expand(3, -1, -1)
    com = torch.tensor([[0.2, 0.1, 0.9], [0.6, 0.1, 0.9], [0.2, 0.1, 0.9]], requires_grad=True)
    loss = balance_loss(points, com, margin_m=0.0)
    assert loss[0] == 0 and loss[2] == 0  # above the middle of the feet
    assert loss[1].item() == pytest.approx(0.2, abs=1e-6)  # 20 cm beyond the front edge
    loss.sum().backward()
    assert com.grad[1, 0] > 0 and com.grad[0].abs().sum() == 0  # back towards the feet
    # a margin asks for the centre of mass that far inside
    assert balance_loss(points[:1], com[:1].detach(), margin_m=0.15)[0].item() == pytest.approx(
        0.05, abs=1e-6
    )


def test_balance_loss_follows_the_hull_between_staggered_feet():
    from flexgrasp.posture import support_margin_m
    from flexgrasp.search.losses import balance_loss

    # two 25 x 10 cm feet, one 30 cm ahead of and 20 cm beside the other: the hull's long
    # edges are oblique, where a polygon of supporting lines in 16 directions bulged 3-4 cm
    rng = np.random.default_rng(0)
    foot = rng.uniform([0, 0], [0.25, 0.1], (200, 2))
    feet = np.concatenate([foot, foot + [0.3, 0.2]])
    points = torch.as_tensor(np.c_[feet, np.zeros(len(feet))], dtype=torch.float32)
    for xy in ([0.2, 0.25], [0.35, 0.05], [0.3, 0.15], [0.27, 0.18]):
        com = np.array([*xy, 0.9])
        margin = support_margin_m(points.double().numpy(), com)
        loss = balance_loss(points[None], torch.tensor(com[None], dtype=torch.float32), 0.02, 0)
        assert loss.item() == pytest.approx(max(-margin, 0.0), abs=2e-3)


def test_balance_loss_reads_only_the_contacts_and_finds_the_same_corners():
    """The contacts are gathered first (a standing body touches with a few dozen of the
    points that may): the loss and its gradient are those of the extreme points over all
    points, ties to the first, bodies without contact included."""
    from flexgrasp.search.losses import balance_loss

    rng = np.random.default_rng(3)
    points = torch.as_tensor(rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.1], (64, 211, 3)))
    points = points.float()
    points[::7, :, 2] += 0.5  # in the air
    points[1, 5:9] = points[1, 4]  # tied extremes
    com = torch.as_tensor(rng.uniform([-0.4, -0.4, 0.8], [0.4, 0.4, 1.0], (64, 3))).float()

    def over_all_points(points, com, band_m=0.02, margin_m=0.02, directions=32):
        angle = torch.arange(directions) * (2 * torch.pi / directions)
        u = torch.stack([torch.cos(angle), torch.sin(angle)], 1)
        touching = points[..., 2] <= band_m
        reach = (u @ points[..., :2].transpose(1, 2)).masked_fill(~touching[:, None], -1e3)
        corner = torch.gather(points[..., :2], 1, reach.argmax(2)[..., None].expand(-1, -1, 2))
        edge = torch.roll(corner, -1, 1) - corner
        length = edge.norm(dim=-1, keepdim=True)
        normal = torch.where(
            length > 1e-6, torch.stack([edge[..., 1], -edge[..., 0]], -1) / length, u
        )
        beyond = ((com[:, None, :2] - corner) * normal.detach()).sum(-1)
        beyond = torch.where(touching.any(1, keepdim=True), beyond, torch.tensor(1.0))
        return torch.relu(beyond.amax(1) + margin_m)

    grads = []
    for loss_of in (balance_loss, over_all_points):
        p, c = points.clone().requires_grad_(), com.clone().requires_grad_()
        loss = loss_of(p, c)
        loss.sum().backward()
        grads.append((loss.detach(), p.grad, c.grad))
    assert (grads[0][0] > 0).any() and (grads[0][0] == 0).any()
    for ours, reference in zip(grads[0], grads[1], strict=True):
        assert torch.equal(ours, reference)


def test_free_arm_and_flat_feet_losses():
    from flexgrasp.search.losses import flat_feet_loss, free_arm_loss

    shoulder = torch.tensor([[0.0, 0.0, 1.4]] * 3)
    wrist = torch.tensor([[0.0, 0.0, 0.8], [0.0, 0.0, 1.3], [0.0, 0.0, 1.8]])
    assert free_arm_loss(wrist, shoulder).tolist() == pytest.approx([0.0, 0.05, 0.55])
    heels = torch.tensor([[0.0, 0.1], [0.08, 0.1], [0.08, 0.1]])
    feet_only = torch.tensor([True, True, False])  # the last one kneels
    assert flat_feet_loss(heels, feet_only).tolist() == pytest.approx([0.0, 0.07, 0.0])


def test_crouch_and_free_arm_out_losses():
    from flexgrasp.search.losses import crouch_loss, free_arm_out_loss

    hips = torch.tensor([[[0.1, 0.0, 0.9], [-0.1, 0.0, 0.9]]] * 2)
    knees = hips - torch.tensor([0.0, 0.0, 0.45])
    straight = knees - torch.tensor([0.0, 0.0, 0.45])
    # a knee bent 90 deg: the shank runs backwards, horizontally
    bent = knees + torch.tensor([0.0, -0.45, 0.0])
    ankles = torch.stack([straight[0], torch.stack([straight[1, 0], bent[1, 1]])])
    free = math.radians(30)
    loss = crouch_loss(hips, knees, ankles, free)
    assert loss.tolist() == pytest.approx([0.0, math.radians(60)], abs=1e-5)
    ankles.requires_grad_(True)
    crouch_loss(hips, knees, ankles, free).sum().backward()
    assert ankles.grad[1, 1].abs().sum() > 0 and ankles.grad[0].abs().sum() == 0

    shoulder = torch.zeros(3, 3)
    outward = torch.tensor([[1.0, 0.0, 0.0]] * 3)
    elbow = torch.tensor([[0.0, 0.0, -0.3], [0.0, 0.2, -0.2], [0.3, 0.0, 0.0]])  # down, ahead, out
    loss = free_arm_out_loss(shoulder, elbow, outward, math.radians(30))
    assert loss.tolist() == pytest.approx([0.0, 0.0, 0.5])


def test_free_arm_hang_loss_counts_the_wrist_beyond_its_cone():
    from flexgrasp.search.losses import free_arm_hang_loss

    shoulder = torch.zeros(4, 3)
    # hanging; 20 deg forward; the hand held out at 60 deg (a bent elbow); straight out
    angles = [0.0, 20.0, 60.0, 90.0]
    wrist = torch.tensor(
        [[0.0, math.sin(math.radians(a)), -math.cos(math.radians(a))] for a in angles]
    )
    wrist = 0.5 * wrist
    loss = free_arm_hang_loss(shoulder, wrist, math.radians(30))
    assert loss.tolist() == pytest.approx([0, 0, math.radians(30), math.radians(60)], abs=1e-6)
    wrist.requires_grad_(True)
    free_arm_hang_loss(shoulder, wrist, math.radians(30)).sum().backward()
    assert torch.isfinite(wrist.grad).all()  # the hanging arm's zero horizontal is no NaN
    assert wrist.grad[2, 1] > 0 and wrist.grad[1].abs().sum() == 0  # descent: towards hanging


def test_stance_loss_counts_feet_apart_beyond_the_limit():
    from flexgrasp.search.losses import stance_loss

    left = torch.tensor([[0.1, 0.0, 0.05], [0.3, 0.2, 0.05], [0.1, 0.4, 0.0]])
    right = torch.tensor([[-0.1, 0.0, 0.05], [-0.3, -0.2, 0.05], [-0.1, 0.4, 0.3]])
    # 20 cm apart; a straddle 72 cm apart; 20 cm apart, one foot lifted (only the floor plane)
    loss = stance_loss(left, right, 0.45)
    assert loss.tolist() == pytest.approx([0.0, math.hypot(0.6, 0.4) - 0.45, 0.0], abs=1e-6)

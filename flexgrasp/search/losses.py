"""The FLEX loss terms (paper section 4.3), each per candidate human: shape (B,).

All distances in metres, angles in radians; ``sd`` is a signed distance to the (thickened)
obstacles, negative inside.
"""

from __future__ import annotations

import numpy as np
import torch

from flexgrasp.geometry.graph import largest_components


def hand_match_loss(
    body_hand: torch.Tensor, grasp_hand: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """Weighted mean L2 distance between corresponding hand vertices.

    body_hand, grasp_hand: (B, H, 3); weights: (H,) (the wrist region weighs 3, the rest 1).
    """
    dist = (body_hand - grasp_hand).norm(dim=-1)
    return (dist * weights).sum(1) / weights.sum()


def obstacle_intersection_loss(sd: torch.Tensor) -> torch.Tensor:
    """Mean over body vertices of |min(0, sd)|: sd (B, V) -> (B,)."""
    return torch.relu(-sd).mean(1)


def sphere_obstacle_loss(sd: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
    """Mean over spheres inside the body of how far (m) an obstacle reaches into them,
    max(0, r - sd(centre)): sd (B, S) at the centres, radii (S,) -> (B,). Not in the paper:
    it sees a thin board through a head or a foot, which the vertices' own distances miss
    (:mod:`flexgrasp.models.inner_spheres`)."""
    return torch.relu(radii - sd).mean(1)


def obstacle_connectivity_loss(
    sd: torch.Tensor, edges: np.ndarray, num_vertices: int | None = None
) -> torch.Tensor:
    """Penalty on body parts that passed *through* an obstacle.

    sd: (B, S) signed distances of the subsampled body graph's vertices; edges: (E, 2) its
    edges. Vertices inside (sd < 0) are removed; the outside vertices that are not in the
    largest remaining component are penalized by their distance to the obstacle, summed and
    divided by ``num_vertices`` (default S). -> (B,)
    """
    keep = (sd.detach() >= 0).cpu().numpy()
    discon = np.zeros_like(keep)
    # a body with no vertex inside is one component: only the others need the graph search
    cut = np.flatnonzero(~keep.all(1))
    if len(cut):
        discon[cut] = keep[cut] & ~largest_components(edges, keep[cut])
    n = sd.shape[1] if num_vertices is None else num_vertices
    return (sd * torch.as_tensor(discon, device=sd.device)).sum(1) / n


def gaze_loss(head_back: torch.Tensor, head_front: torch.Tensor, target: torch.Tensor):
    """Angle (radians) between the head's back->front vector and back->target.

    head_back, head_front: (B, 3); target: (3,) or (B, 3). -> (B,)
    """
    a = torch.nn.functional.normalize(head_front - head_back, dim=-1)
    b = torch.nn.functional.normalize(target - head_back, dim=-1)
    # clamped short of +-1: acos has an infinite slope there
    return torch.arccos((a * b).sum(-1).clamp(-1 + 1e-6, 1 - 1e-6))


# ------------------------------------------------------------------------------ posture terms
# Not in the paper: they keep the humans looking like people reaching for something (a
# relaxed free arm, balance, flat feet where they reach, least effort); small weights, so
# that the paper's terms still rule. Each has an ablation (``search.ablation``).
def free_arm_loss(
    wrist: torch.Tensor, shoulder: torch.Tensor, drop_m: float = 0.15
) -> torch.Tensor:
    """How far (m) the free wrist is above a point ``drop_m`` below its shoulder: wrist,
    shoulder (B, 3) -> (B,). A hanging arm, a hand on the hip or thigh costs nothing."""
    return torch.relu(wrist[:, 2] - (shoulder[:, 2] - drop_m))


def free_arm_out_loss(
    shoulder: torch.Tensor, elbow: torch.Tensor, outward: torch.Tensor, max_out_rad: float
) -> torch.Tensor:
    """How far the free upper arm points out to the side beyond ``max_out_rad``: the sine of
    its direction's component along ``outward`` (the body's horizontal lateral axis, towards
    that arm), less the sine of the limit. shoulder, elbow, outward (B, 3) -> (B,). An arm
    hanging, reaching forward or resting on the furniture costs nothing."""
    arm = torch.nn.functional.normalize(elbow - shoulder, dim=-1)
    return torch.relu((arm * outward).sum(-1) - float(np.sin(max_out_rad)))


def free_arm_hang_loss(shoulder: torch.Tensor, wrist: torch.Tensor, max_rad: float) -> torch.Tensor:
    """How far (radians) the free arm's shoulder -> wrist is from straight down beyond
    ``max_rad``: shoulder, wrist (B, 3) -> (B,). It sees a hand held out in the air on a bent
    elbow, which the upper arm's angles miss; a hanging arm, or one slightly forward or out,
    costs nothing."""
    arm = wrist - shoulder
    from_down = torch.atan2(arm[:, :2].norm(dim=-1), -arm[:, 2])
    return torch.relu(from_down - max_rad)


def stance_loss(foot_left: torch.Tensor, foot_right: torch.Tensor, max_m: float) -> torch.Tensor:
    """How far (m) the feet stand further apart on the floor plane than ``max_m``: the feet's
    centres (B, 3) -> (B,). A straddle or a lunge costs; feet a shoulder width apart, or one
    a step ahead, do not."""
    return torch.relu((foot_left[:, :2] - foot_right[:, :2]).norm(dim=-1) - max_m)


def crouch_loss(
    hips: torch.Tensor, knees: torch.Tensor, ankles: torch.Tensor, free_rad: float
) -> torch.Tensor:
    """Summed knee flexion (radians) beyond ``free_rad``, what the object's height asks for:
    hips, knees, ankles (B, 2, 3) of both legs -> (B,). A needless squat, kneel or lunge
    costs; straight or slightly bent legs do not."""
    thigh, shank = knees - hips, ankles - knees
    flexion = torch.atan2(torch.linalg.cross(thigh, shank).norm(dim=-1), (thigh * shank).sum(-1))
    return torch.relu(flexion - free_rad).sum(-1)


#: the balance term's defaults: the floor band of contacts (m), the support polygon's
#: shrinking (m), the directions its corners are found in
BALANCE_BAND_M, BALANCE_MARGIN_M, BALANCE_DIRECTIONS = 0.02, 0.02, 32
#: the flat-feet term's heel lift (m) that costs nothing
FLAT_FEET_LIFT_M = 0.01


def balance_directions(directions: int = BALANCE_DIRECTIONS) -> torch.Tensor:
    """(D, 2) float32 horizontal unit vectors, evenly around the circle from +x: where
    :func:`balance_loss` looks for the support polygon's corners."""
    angle = torch.arange(directions) * (2 * torch.pi / directions)
    return torch.stack([torch.cos(angle), torch.sin(angle)], 1).to(torch.float32)


def balance_loss(
    points: torch.Tensor,
    com: torch.Tensor,
    band_m: float = BALANCE_BAND_M,
    margin_m: float = BALANCE_MARGIN_M,
    directions: int = BALANCE_DIRECTIONS,
) -> torch.Tensor:
    """How far (m) the centre of mass, on the floor, lies outside the support polygon of the
    points within ``band_m`` of the floor, shrunk by ``margin_m``: points (B, P, 3) with the
    floor at z = 0 (those that may touch it), com (B, 3) -> (B,); where none touches, the
    support is taken 1 m behind every direction (a large loss).

    The polygon is found without gradient as the contacts furthest out in ``directions``
    horizontal directions, in turn around the feet: consecutive extreme contacts are the
    convex hull's corners and the segments between them its edges (or chords across it where
    two corners fell between two directions: the polygon is then a little smaller than the
    hull, never larger). The loss is the largest signed distance of the centre of mass beyond
    an edge's line, differentiable w.r.t. the centre of mass and the corners.

    Why edges, not the support function itself: a polygon of ``directions`` supporting lines
    circumscribes the hull, and between two feet (edges 20-40 cm long, normals between two
    sampled directions) it reaches 3-4 cm beyond the hull: a centre of mass 1.6 cm outside
    the feet cost nothing at 16 directions."""
    u = balance_directions(directions).to(points)  # (D, 2)
    with torch.no_grad():
        touching = points[..., 2] <= band_m  # (B, P)
        # the contacts first, in their order (a tie goes to the first, as over all points):
        # standing bodies touch with a few dozen of the points that may
        k = max(int(touching.sum(1).max()), 1) if touching.numel() else 1
        order = torch.argsort(touching.to(torch.uint8), dim=1, descending=True, stable=True)
        order = order[:, :k]
        xy = torch.gather(points[..., :2], 1, order[..., None].expand(-1, -1, 2))
        # (B, D, K): the arg-max runs along contiguous memory
        reach = (u @ xy.transpose(1, 2)).masked_fill_(~touching.gather(1, order)[:, None], -1e3)
        extreme = order.gather(1, reach.argmax(2))  # (B, D) the contact furthest out in each
    corner = torch.gather(points[..., :2], 1, extreme[..., None].expand(-1, -1, 2))  # (B, D, 2)
    with torch.no_grad():
        # counter-clockwise edges; a corner hit by two directions in a row has none, and the
        # direction's own supporting line stands in (it passes through that corner)
        edge = torch.roll(corner, -1, 1) - corner
        length = edge.norm(dim=-1, keepdim=True)
        normal = torch.where(
            length > 1e-6, torch.stack([edge[..., 1], -edge[..., 0]], -1) / length, u
        )
    beyond = ((com[:, None, :2] - corner) * normal).sum(-1)  # (B, D) signed, + outside
    beyond = torch.where(touching.any(1, keepdim=True), beyond, beyond.new_full((), 1.0))
    return torch.relu(beyond.amax(1) + margin_m)


def flat_feet_loss(
    heels: torch.Tensor, feet_only: torch.Tensor, lift_m: float = FLAT_FEET_LIFT_M
) -> torch.Tensor:
    """How far (m) the lower heel is above the floor when only feet touch it: heels (B, 2)
    heights of the left and right heel (their lowest vertex), feet_only (B,) bool -> (B,).
    Standing on both tiptoes costs; one flat foot, kneeling or sitting does not."""
    return torch.relu(heels.amin(1) - lift_m) * feet_only.to(heels)


def static_effort_loss(torques: torch.Tensor) -> torch.Tensor:
    """Summed gravity torques (N m): torques (B, T) at the joints -> (B,)."""
    return torques.abs().sum(1)


# ------------------------------------------------------------------------------ finger contact
# Not in the paper: after the search, the kept humans' fingers are closed onto the object
# (:mod:`flexgrasp.search.contact`), so that a hand that ends a few millimetres short of the
# surface touches it. ``sd`` here is the exact signed distance of hand vertices to the object.
def finger_gap_loss(sd: torch.Tensor, near: torch.Tensor, gap_m: float) -> torch.Tensor:
    """Summed squared gap (m^2) beyond ``gap_m`` of the hand vertices that started near the
    object: sd (B, H), near (B, H) bool -> (B,)."""
    return (torch.relu(sd - gap_m).square() * near.to(sd)).sum(1)


def object_in_hand_loss(
    object_points: torch.Tensor,
    hand_points: torch.Tensor,
    hand_normals: torch.Tensor,
    owner: torch.Tensor,
    batch: int,
) -> torch.Tensor:
    """Summed squared depth (m^2) of object points behind the tangent plane of their nearest
    hand vertex, per hand: object_points, hand_points (that nearest vertex), hand_normals (its
    outward unit normal), all (P, 3); owner (P,) the hand of each pair in 0..batch-1 -> (batch,).
    Near the surface (a few mm) the plane stands in for the hand mesh's signed distance."""
    depth = torch.relu(-((object_points - hand_points) * hand_normals).sum(-1))
    return hand_points.new_zeros(batch).index_add(0, owner, depth.square())


def penetration_depth_loss(sd: torch.Tensor) -> torch.Tensor:
    """Summed squared depth (m^2) of points inside a surface: sd (B, H) -> (B,)."""
    return torch.relu(-sd).square().sum(1)

"""Finishing: the kept humans' right arm brought onto the grasp, then their fingers onto the
object, after the search (both arms and both hands for two-handed grasps). Not in the paper
(``search.ablation=paper`` leaves both out).

Why: the search ranks bodies whose hand is a few millimetres from the grasp (the latent
search stops there: 500 iterations, then the best 16), and the grasp prior's hands end a few
millimetres short of the object's surface in places, while the paper's contact counts an
object vertex only within 1 mm of the human. Both gaps are small; closing them by direct
steps on a few joints, with everything else fixed, costs a fraction of a second and leaves
the postures the priors chose as they were.

1. **Reach** (``search.reach_steps``, ablation ``no_reach``): Adam steps (``search.reach_lr``
   radians a step: the hand moves ~0.5 mm a step, below the gaps it closes) on offsets to the
   decoded pose's right-arm joints (collarbone to wrist: ``BodyModel.right_arm_joints``) that
   lower the paper's hand-matching and obstacle terms (the search's weights and vertex
   subsets), within the joint limits. The pose-ground prior keeps reading the decoded pose.
   Two hands: both arms, ``search.two_hand_reach_steps`` steps (their gaps were larger: one
   of the two hands often ended 30-90 mm short in a compartment), and with
   ``search.two_hand_reach_head`` the neck and head too, kept out of the obstacles on 1,024
   head vertices (a head grazing the board above a low compartment). With
   ``search.reach_solver = gauss_newton`` (the fast preset; one hand) the same loss is
   lowered by damped Gauss-Newton steps instead (:func:`reach_grasp_gauss_newton`): Adam's
   steps of ~0.5 mm take ~100 to close a centimetre and then jitter by their size, where a
   Gauss-Newton step jumps to the model's minimum.
2. **Contact** (``search.contact_steps``, ablation ``no_contact``): Adam steps on the finger
   joints of the body's hand, at the wrist the reach left: hand vertices that start within
   ``search.contact_band_m`` of the object are drawn to ``search.contact_gap_m`` of its
   surface, any inside the object or the obstacles pushed out
   (``search.w_contact_penetration``), and the object's vertices kept out of the hand
   (``search.w_contact_object_inside``: hand vertices on the surface still let the triangles
   between them cut into it, at the object's edges and corners), the change kept small
   (``search.w_contact_prior``) and within the joint limits. Distances to the object
   are exact (the bounding-volume hierarchy of :class:`ExactSDF`): the band is thinner than the
   search grid's voxels. The same fingers go to the grasp's hand at the grasp prior's wrist,
   so that the hand-matching residual keeps measuring how well the body reached the grasp.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import roma
import torch
from scipy.spatial import cKDTree

from flexgrasp.config import ReachSolver, SearchConfig
from flexgrasp.geometry.normals import incident_faces, vertex_normals_at
from flexgrasp.geometry.rotations import rotvec_to_rotmat
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.models import HandModel
from flexgrasp.search.losses import (
    finger_gap_loss,
    hand_match_loss,
    object_in_hand_loss,
    obstacle_intersection_loss,
    penetration_depth_loss,
)
from flexgrasp.search.problem import Candidates, Evaluation, Finish, GraspProblem

#: hand vertices further than this (m) from the object at the start cannot reach it in a few
#: degrees: they are not queried
_REACHABLE_M = 0.03
#: squared distances (m^2) scaled to the order of the finger prior's squared radians
_CONTACT_SCALE = 1e4
#: the exact distances to the object are taken every this many steps, and between them the
#: surface's tangent plane at the closest point stands in: a finger moves ~0.1-0.3 mm a step,
#: far below the curvature of household objects, and the exact queries (BVH distance and
#: winding-number sign, ~55 ms for 16 hands) were 88 % of the step's time
_REQUERY_EVERY = 5
#: object vertices within this distance (m) of a hand vertex are kept out of that hand: the
#: fingers move less than this between two re-queries (5 steps of ~0.1-0.3 mm)
_OBJECT_NEAR_M = 0.005


def reach_grasp(problem: GraspProblem, c: Candidates, ev: Evaluation) -> torch.Tensor:
    """Offsets (B, Ja, 3) axis-angle (radians) to the arm joints (``problem.reach_joints``) of
    the candidates ``c`` (evaluated in full as ``ev``) after ``problem.reach_steps`` Adam
    steps (module docstring); with ``search.reach_solver = gauss_newton`` (one hand), as many
    of :func:`reach_grasp_gauss_newton`'s."""
    s, body = problem.cfg.search, problem.body
    if s.reach_solver == ReachSolver.gauss_newton and not problem.two_handed:
        return reach_grasp_gauss_newton(problem, ev, problem.reach_steps)
    arm = problem.reach_joints
    pose0 = ev.body_pose.detach()
    fingers = ev.hand_rotmat.detach()
    grasp_hand = ev.grasp_vertices.detach()[:, problem.hand_model_ids]
    left_fingers = left_hand = None
    if problem.two_handed:  # both arms onto their grasps
        left_fingers = ev.left_hand_rotmat.detach()
        left_hand = ev.left_grasp_vertices.detach()[:, problem.hand_model_ids]
    offset = torch.zeros(len(pose0), len(arm), 3, device=pose0.device, requires_grad=True)
    opt = torch.optim.Adam([offset], lr=s.reach_lr)
    w = problem.weights
    # the search's subset first (its hand positions hold), then the head's own vertices
    n_search, head = len(problem.search_ids), problem.reach_head_ids
    ids = torch.cat([problem.search_ids, head]) if len(head) else problem.search_ids
    for _ in range(problem.reach_steps):
        pose = pose0.clone()
        pose[:, arm] = pose0[:, arm] + offset
        out = body(
            pose,
            global_orient=ev.global_orient,
            right_hand_pose=fingers,
            vertex_ids=ids,
            left_hand_pose=left_fingers,
        )
        verts = out.vertices + ev.transl[:, None]  # the floor contact stays where it was
        apart = hand_match_loss(verts[:, problem.pos_hand], grasp_hand, problem.hand_weights)
        if left_hand is not None:
            apart = apart + hand_match_loss(
                verts[:, problem.pos_hand_left], left_hand, problem.hand_weights
            )
        sd = problem.obstacle_sd(verts)
        inside = obstacle_intersection_loss(sd[:, :n_search])
        if len(head):  # its own mean: only the neck and head move these vertices
            inside = inside + obstacle_intersection_loss(sd[:, n_search:])
        loss = w["hand_match"] * apart + w["obstacle_inter"] * inside
        if body.limits is not None:
            loss = loss + body.limits.penalty(pose)
        opt.zero_grad(set_to_none=True)
        loss.sum().backward()
        opt.step()
    return offset.detach()


#: the Gauss-Newton reach's finite-difference step (radians): the hand moves ~0.5 mm, far
#: above float32's resolution a metre from the origin (~0.1 um), far below the arm's arcs
_FD_RAD = 1e-3
#: an L1 term's residuals below this (m) weigh as if this far (IRLS: weight 1 / |r|; the
#: quadratic s^2 / (2 f) + f / 2 still lies above |s|). The hands' distances are closed to a
#: tenth of a millimetre; the depths' floor is wider, or the vertices just inside weigh so
#: much that they pin the arm where it is (a hand held by a board stayed 3-5 mm further
#: than Adam's after 30-60 steps)
_IRLS_FLOOR_M = 1e-4
_IRLS_DEPTH_FLOOR_M = 1e-3
#: the most a Gauss-Newton step turns a joint component (radians): the linearization's reach
_GN_MAX_STEP_RAD = 0.05
#: the most the Gauss-Newton reach turns a joint component in all (radians): the range 150
#: of Adam's 1 mrad steps cover. The reach closes the search's last gaps; it does not
#: re-pose the arm (the pose prior does not see it)
_GN_MAX_OFFSET_RAD = 0.15
#: Gauss-Newton steps per finite-difference Jacobian
_GN_JACOBIAN_EVERY = 3


def reach_grasp_gauss_newton(problem: GraspProblem, ev: Evaluation, iters: int) -> torch.Tensor:
    """:func:`reach_grasp`'s offsets (B, Ja, 3) radians after ``iters`` damped Gauss-Newton
    steps on the same loss (hand-matching, obstacle and joint-limit terms, the search's
    weights and vertex subsets). The L1 terms are majorized by quadratics at the current
    offsets (iteratively reweighted least squares); the vertices' Jacobian comes from finite
    differences every ``_GN_JACOBIAN_EVERY`` steps; a body keeps a step only where its loss
    falls, else its damping grows (Levenberg-Marquardt); each offset component stays within
    ``_GN_MAX_OFFSET_RAD``. docs/method.md, "Finishing steps"."""
    body, w = problem.body, problem.weights
    arm = problem.reach_joints
    pose0 = ev.body_pose.detach()
    b, n = len(pose0), 3 * len(arm)
    if problem.two_handed:
        raise ValueError("the Gauss-Newton reach moves one arm; two hands take Adam's steps")
    fingers = ev.hand_rotmat.detach()
    at, target = problem.pos_hand, ev.grasp_vertices.detach()[:, problem.hand_model_ids]
    hand_w = problem.hand_weights / problem.hand_weights.sum()
    ids = problem.search_ids
    # the Jacobian's rows: the vertices the arm moves (the others' rows are zero, and so
    # their terms in the normal equations); ~37 % of anny's 944, the hand's among them
    moved = problem.reach_moved_rows
    position = torch.full((len(ids),), -1, dtype=torch.long, device=ids.device)
    position[moved] = torch.arange(len(moved), device=ids.device)
    at_moved = position[at]
    # the obstacle term's mean as weights (obstacle_intersection_loss's mean, summed so): the
    # IRLS weights below take the same per-vertex share
    share = torch.full((len(ids),), 1.0 / len(ids), device=pose0.device)
    share_moved = share[moved]  # the Jacobian's rows' shares, once
    limits = body.limits
    lo = hi = None
    if limits is not None:
        lo = limits.lower.to(pose0)[arm].reshape(-1)
        hi = limits.upper.to(pose0)[arm].reshape(-1)

    def pose_and_vertices(theta: torch.Tensor, rows: torch.Tensor, vertex_ids=ids):
        pose = pose0[rows].clone()
        pose[:, arm] = pose[:, arm] + theta.reshape(len(rows), len(arm), 3)
        out = body(
            pose,
            global_orient=ev.global_orient[rows],
            right_hand_pose=fingers[rows],
            vertex_ids=vertex_ids,
        )
        return pose, out.vertices + ev.transl[rows][:, None]

    def loss_of(pose, verts, sd) -> torch.Tensor:
        total = w["hand_match"] * hand_match_loss(verts[:, at], target, problem.hand_weights)
        total = total + w["obstacle_inter"] * (torch.relu(-sd) * share).sum(1)
        if limits is not None:
            total = total + limits.penalty(pose)
        return total

    def obstacle(verts):
        if problem.obstacle_grid is None:
            ones = verts.new_ones(verts.shape[:-1])
            return ones, torch.zeros_like(verts)
        sd, grad = problem.obstacle_grid.value_and_grad(verts.reshape(-1, 3))
        return sd.reshape(verts.shape[:-1]), grad.reshape(verts.shape)

    every = torch.arange(b, device=pose0.device)
    probes = _FD_RAD * torch.eye(n, device=pose0.device)  # (n, n)
    probe_rows = every.repeat_interleave(n)  # the body of each perturbed copy
    theta = torch.zeros(b, n, device=pose0.device)
    damping = torch.full((b,), 1e-3, device=pose0.device)
    with torch.no_grad():
        pose, x0 = pose_and_vertices(theta, every)
        sd, grad = obstacle(x0)
        current = loss_of(pose, x0, sd)
        for it in range(iters):
            if it % _GN_JACOBIAN_EVERY == 0:  # the arm moves little between: the chord method
                probed = (theta[:, None] + probes).reshape(-1, n)
                _, x = pose_and_vertices(probed, probe_rows, ids[moved])
                x = x.reshape(b, n, *x.shape[1:])
                jac = (x - x0[:, None, moved]) / _FD_RAD  # (B, n, M, 3)
            # w * sum_h c_h |d_h| majorized by w * sum_h c_h |d_h|^2 / (2 |d_h,now|)
            d = x0[:, at] - target
            c = w["hand_match"] * hand_w / d.norm(dim=-1).clamp_min(_IRLS_FLOOR_M)
            jh = jac[:, :, at_moved]
            a = torch.einsum("bnhk,bh,bmhk->bnm", jh, c, jh)
            g = torch.einsum("bnhk,bh,bhk->bn", jh, c, d)
            # the vertices inside (sd < 0): w * mean |sd| majorized the same way
            js = torch.einsum("bnvk,bvk->bnv", jac, grad[:, moved])
            sd_m = sd[:, moved]
            depth = sd_m.abs().clamp_min(_IRLS_DEPTH_FLOOR_M)
            c = w["obstacle_inter"] * share_moved * (sd_m < 0) / depth
            a = a + torch.einsum("bnv,bv,bmv->bnm", js, c, js)
            g = g + torch.einsum("bnv,bv,bv->bn", js, c, sd_m)
            if limits is not None:  # sum of squared violations: exactly quadratic
                p = pose[:, arm].reshape(b, -1)
                r = torch.where(p < lo, p - lo, torch.where(p > hi, p - hi, torch.zeros_like(p)))
                a = a + torch.diag_embed(2.0 * (r != 0).to(r))
                g = g + 2.0 * r
            # components held at the offsets' bound whose descent points further out stay
            # there (projected Gauss-Newton: they leave the system as fixed variables)
            held = (theta.abs() >= _GN_MAX_OFFSET_RAD - 1e-6) & (g * theta < 0)
            free = (~held).to(a)
            a = a * free[:, :, None] * free[:, None, :] + torch.diag_embed(1.0 - free)
            g = g * free
            diag = a.diagonal(dim1=1, dim2=2)
            lhs = a + torch.diag_embed(damping[:, None] * diag + 1e-9)
            # solve_ex: a body whose system is singular or not finite gets no step (it raises
            # nothing; the step is refused below or zeroed here)
            step = -torch.linalg.solve_ex(lhs, g[..., None])[0][..., 0].nan_to_num(0.0, 0.0, 0.0)
            trial = theta + step.clamp(-_GN_MAX_STEP_RAD, _GN_MAX_STEP_RAD)
            trial = trial.clamp(-_GN_MAX_OFFSET_RAD, _GN_MAX_OFFSET_RAD)
            pose_t, x_t = pose_and_vertices(trial, every)
            sd_t, grad_t = obstacle(x_t)
            loss_t = loss_of(pose_t, x_t, sd_t)
            better = loss_t < current
            keep = better[:, None]
            theta = torch.where(keep, trial, theta)
            pose = torch.where(keep[..., None], pose_t, pose)
            x0 = torch.where(keep[..., None], x_t, x0)
            sd = torch.where(keep, sd_t, sd)
            grad = torch.where(keep[..., None], grad_t, grad)
            current = torch.where(better, loss_t, current)
            damping = torch.where(better, damping / 3, damping * 5).clamp(1e-6, 1e6)
    return theta.reshape(b, len(arm), 3)


def close_fingers(
    hand: HandModel,
    fingers: torch.Tensor,
    wrist_rot: torch.Tensor,
    wrist_pos: torch.Tensor,
    object_sdf: ExactSDF,
    obstacle_sd: Callable[[torch.Tensor], torch.Tensor],
    s: SearchConfig,
    steps: int,
) -> torch.Tensor:
    """Finger rotations (B, Jh, 3, 3) after ``steps`` Adam steps from ``fingers`` (module
    docstring), the hand's wrist fixed at ``wrist_rot`` (B, 3, 3), ``wrist_pos`` (B, 3) m.

    object_sdf: the object's own surface (its vertices are the ones kept out of the hand);
    obstacle_sd: points (..., 3) -> signed distance (...) m to the obstacles' own surface."""
    limits = hand.limits.to(fingers.device) if hand.limits is not None else None
    with torch.no_grad():
        start = hand(fingers, wrist_rot, wrist_pos).vertices  # (B, H, 3)
        reach = object_sdf.unsigned_distance(start.reshape(-1, 3).cpu().numpy())
        reach = torch.as_tensor(reach, device=start.device).reshape(start.shape[:2])
        ids = torch.nonzero((reach < _REACHABLE_M).any(0)).squeeze(1)
        if len(ids) == 0 or steps == 0:  # no hand near the object: nothing to close
            return fingers
        # each hand's own reachable vertices (the exact queries are the cost of this step)
        reachable = reach[:, ids] < _REACHABLE_M  # (B, K)
        near = object_sdf(start[:, ids][reachable]).abs() < s.contact_band_m
        near = torch.zeros_like(reachable).masked_scatter(reachable, near)
    keep_out = s.w_contact_object_inside > 0
    object_points = torch.as_tensor(object_sdf.vertices).to(start)
    faces = torch.as_tensor(np.asarray(hand.faces), device=start.device)
    incident = incident_faces(faces, start.shape[1]) if keep_out else None
    # the reachable vertices' rows in (B * K, 3): one index_select (a boolean mask's index and
    # its accumulating index_put on the way back were the step's largest operations)
    reachable_rows = torch.nonzero(reachable.reshape(-1)).squeeze(1)
    batch = len(start)
    delta = torch.zeros(fingers.shape[:-1], device=fingers.device, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=s.contact_lr)
    for step in range(steps):
        rot = fingers @ rotvec_to_rotmat(delta)
        if keep_out:  # the whole hand: its normals, and a palm the object may cut into
            whole = hand(rot, wrist_rot, wrist_pos).vertices
            verts = whole.index_select(1, ids)
        else:
            verts = hand(rot, wrist_rot, wrist_pos, vertex_ids=ids).vertices
        points = verts.reshape(-1, 3).index_select(0, reachable_rows)
        if step % _REQUERY_EVERY == 0:
            at, sd_at, normal = _tangent_planes(object_sdf, points)
            if keep_out:
                owner, near_object, nearest = _nearest_hand_vertices(
                    object_points, whole.detach(), _OBJECT_NEAR_M
                )
                # many object points share a nearest vertex: each vertex's normal once; rows
                # of the hands' vertices in vertex-major order (V * B, 3), the model's layout
                pairs, pair_of = torch.unique(nearest * batch + owner, return_inverse=True)
                object_near = object_points[near_object]
        # unreachable vertices stay 3 cm away: no gap, no depth
        sd = verts.new_full(reachable.shape, _REACHABLE_M).masked_scatter(
            reachable, sd_at + ((points - at) * normal).sum(-1)
        )
        depth = penetration_depth_loss(sd) + penetration_depth_loss(obstacle_sd(verts))
        loss = finger_gap_loss(sd, near, s.contact_gap_m) + s.w_contact_penetration * depth
        if keep_out:
            at_pairs = whole.transpose(0, 1).reshape(-1, 3).index_select(0, pairs)
            normals = vertex_normals_at(whole, faces, incident, pairs % batch, pairs // batch)
            # index_select, not [pair_of]: the pairs repeat, and indexing's backward (an
            # accumulating index_put) adds them by atomics in any order on two threads from
            # 32k values on, index_select's (an index_add) in index order, as one thread does
            loss = loss + s.w_contact_object_inside * object_in_hand_loss(
                object_near,
                at_pairs.index_select(0, pair_of),
                normals.index_select(0, pair_of),
                owner,
                batch,
            )
        loss = _CONTACT_SCALE * loss + s.w_contact_prior * delta.square().sum((1, 2))
        if limits is not None:
            loss = loss + limits.penalty(roma.rotmat_to_rotvec(rot))
        opt.zero_grad(set_to_none=True)
        loss.sum().backward()
        opt.step()
    with torch.no_grad():
        return fingers @ rotvec_to_rotmat(delta)


def _nearest_hand_vertices(
    object_points: torch.Tensor, hands: torch.Tensor, within_m: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The object points (O, 3) within ``within_m`` of a vertex of each hand (B, H, 3), as
    three (P,) index arrays: the hand, the object point, that hand's nearest vertex."""
    owner, point, nearest = [], [], []
    query = object_points.detach().cpu().numpy()
    for b, hand in enumerate(hands.cpu().numpy()):
        # only the object points in the hand's box are queried (scanned objects: 1e5 points)
        box = np.all((query >= hand.min(0) - within_m) & (query <= hand.max(0) + within_m), 1)
        candidates = np.flatnonzero(box)
        d, j = cKDTree(hand).query(query[candidates], distance_upper_bound=within_m)
        keep = np.isfinite(d)
        found, j = candidates[keep], j[keep]
        owner.append(np.full(len(found), b))
        point.append(found)
        nearest.append(j)
    return tuple(torch.as_tensor(np.concatenate(x)).long() for x in (owner, point, nearest))


def _tangent_planes(
    sdf: ExactSDF, points: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where the distance field is linearised: the points (N, 3) themselves (detached), their
    exact signed distances (N,) m and the field's unit gradients there (N, 3)."""
    at = points.detach()
    sd, grad = sdf.value_and_grad(at.cpu().numpy())
    return at, torch.as_tensor(sd).to(at), torch.as_tensor(grad).to(at)


def _close_body_fingers(problem: GraspProblem, ev: Evaluation, left: bool = False) -> torch.Tensor:
    """:func:`close_fingers` for the bodies evaluated in full as ``ev``, at their own wrists
    (left: the left hand of a two-handed grasp, as the mirrored hand model)."""
    body = problem.body
    fingers = ev.hand_rotmat.detach()
    left_fingers = None
    if ev.left_hand_rotmat is not None:
        left_fingers = ev.left_hand_rotmat.detach()
    with torch.no_grad():
        out = body(
            ev.body_pose,
            global_orient=ev.global_orient,
            right_hand_pose=fingers,
            left_hand_pose=left_fingers,
        )
        frame = body.left_wrist_frame if left else body.right_wrist_frame
        wrist_rot, wrist_pos = frame(out)
    margin = problem.cfg.geometry.obstacle_margin_m  # the obstacles' own surface, not thickened
    return close_fingers(
        problem.left_hand_model if left else body.make_hand_model(),
        left_fingers if left else fingers,
        wrist_rot,
        wrist_pos + ev.transl,
        problem.object_exact,
        lambda p: problem.obstacle_sd(p) + margin,
        problem.cfg.search,
        problem.contact_steps,
    )


def finish(
    problem: GraspProblem, c: Candidates, refine_iters: int | None
) -> tuple[Evaluation, torch.Tensor, dict[str, float]]:
    """The kept candidates ``c`` evaluated in full after the finishing steps the problem
    allows (reach, then contact); their total loss (B,) on all vertices before those steps
    (what the search chose them by, and what ranks them); the seconds each step took."""
    with torch.no_grad():
        ev = problem.evaluate(c, refine_iters=refine_iters, full=True)
    searched = ev.total
    timings: dict[str, float] = {}
    if len(c) == 0:
        return ev, searched, timings
    done = Finish()
    if problem.reach_steps:
        t0 = time.perf_counter()
        done.arm_offset = reach_grasp(problem, c, ev)
        with torch.no_grad():
            ev = problem.evaluate(c, refine_iters=refine_iters, full=True, finish=done)
        timings["reach_s"] = round(time.perf_counter() - t0, 3)
    if problem.contact_steps:
        t0 = time.perf_counter()
        done.fingers = _close_body_fingers(problem, ev)
        if problem.two_handed:
            done.left_fingers = _close_body_fingers(problem, ev, left=True)
        with torch.no_grad():
            ev = problem.evaluate(c, refine_iters=refine_iters, full=True, finish=done)
        timings["contact_s"] = round(time.perf_counter() - t0, 3)
    return ev, searched, timings


__all__ = ["close_fingers", "finish", "reach_grasp", "reach_grasp_gauss_newton"]

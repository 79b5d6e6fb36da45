"""The finishing steps after the search: the right arm onto the grasp, the fingers onto the
object; each switched off by its ablation, both by ``paper``."""

import dataclasses

import numpy as np
import pytest
import torch

from flexgrasp.config import Config
from flexgrasp.data.objects import load_object
from flexgrasp.geometry.rotations import approach_frames
from flexgrasp.geometry.sampling import fibonacci_sphere
from flexgrasp.geometry.sdf import ExactSDF
from flexgrasp.metrics import object_contact_penetration
from flexgrasp.models.base import SEGMENTS
from flexgrasp.scene import DEMO_SCENE, load_scene
from flexgrasp.search import Models
from flexgrasp.search.finishing import close_fingers, finish, reach_grasp
from flexgrasp.search.flex import flex_search
from flexgrasp.search.losses import hand_match_loss, obstacle_intersection_loss
from flexgrasp.search.problem import GraspProblem

SMALL = [
    "search.latents=24",
    "search.iters=40",
    "search.prune_iters=[10,20]",
    "search.keep=6",
    "search.grasp_refine_from_iter=30",
    "search.lr_drop_iter=30",
    "geometry.sdf_voxel_m=0.02",
]


@pytest.fixture(scope="module")
def models():
    return Models.load(Config())


@pytest.fixture(scope="module")
def searched_once(models):
    problem = GraspProblem(load_scene(DEMO_SCENE), models, Config().with_overrides(SMALL))
    return problem, flex_search(problem).candidates


@pytest.fixture
def searched(searched_once):
    """A small search on the demo scene, and its kept candidates (the problem's finishing
    settings as they were after each test)."""
    problem, cand = searched_once
    kept = problem.cfg, problem.reach_steps, problem.contact_steps
    yield problem, cand
    problem.cfg, problem.reach_steps, problem.contact_steps = kept


def _apart_mm(ev, body) -> np.ndarray:
    vs = body.vertex_sets
    d = ev.vertices[:, vs.right_hand] - ev.grasp_vertices[:, vs.hand_vertex_ids]
    return 1000 * d.norm(dim=-1).mean(1).numpy()


@pytest.mark.parametrize(
    "ablation, reach, contact",
    [
        ("none", True, True),
        ("no_reach", False, True),
        ("no_contact", True, False),
        ("paper", False, False),
        ("no_posture", True, True),
    ],
)
def test_each_ablation_owns_its_finishing_steps(models, ablation, reach, contact):
    problem = GraspProblem(
        load_scene(DEMO_SCENE), models, Config().with_overrides([f"search.ablation={ablation}"])
    )
    assert (problem.reach_steps > 0) == reach and (problem.contact_steps > 0) == contact
    if ablation == "paper":  # the paper's FLEX: no posture term either
        assert all(problem.weights[t] == 0 for t in ("free_arm", "balance", "flat_feet", "effort"))


# the most a joint turns: Adam moves each axis-angle component by about lr a step at most
# (90 steps of 1 mrad: ~9 deg); Gauss-Newton's offsets stay within 0.15 rad a component
@pytest.mark.parametrize(
    "solver, steps, most_deg", [("adam", 90, 10.0), ("gauss_newton", 30, 15.0)]
)
def test_reach_brings_the_body_hand_onto_the_grasp(searched, solver, steps, most_deg):
    problem, cand = searched
    problem.contact_steps = 0
    problem.reach_steps = 0
    before, _, _ = finish(problem, cand, None)
    problem.reach_steps = steps
    problem.cfg = problem.cfg.with_overrides([f"search.reach_solver={solver}"])
    after, searched, timings = finish(problem, cand, None)
    assert torch.equal(searched, before.total)  # what the search chose them by
    a, b = _apart_mm(before, problem.body), _apart_mm(after, problem.body)
    assert "reach_s" in timings
    # closer on the whole; no hand much further, but one whose arm the search left inside an
    # obstacle, which the obstacle term pushes out, away from its (penetrating) grasp
    segments = np.asarray(problem.body.skeleton.segment_of_vertex)
    arm_ids = np.flatnonzero(
        np.isin(segments, [SEGMENTS.index(f"{s}.R") for s in ("upperarm", "forearm", "hand")])
    )
    stuck = (problem.obstacle_sd(before.vertices[:, arm_ids]) < 0).any(1).numpy()
    assert b.mean() < a.mean() - 1.0 and ((b < a + 1.0) | stuck).all(), (a, b, stuck)
    # only the right arm moved, by offsets of a few degrees per joint
    arm = problem.body.right_arm_joints
    others = np.setdiff1d(np.arange(problem.body.num_body_joints), arm)
    assert torch.equal(after.body_pose[:, others], before.body_pose[:, others])
    moved = (after.body_pose[:, arm] - before.body_pose[:, arm]).norm(dim=-1)
    assert 0 < float(moved.max()) < np.deg2rad(most_deg)
    # the pose-ground prior's orientation and the floor contact are kept
    assert torch.equal(after.global_orient, before.global_orient)
    assert float(after.vertices[..., 2].amin(1).abs().max()) < 1e-5


def test_gauss_newton_reach_ends_lower_than_adam(searched):
    """30 Gauss-Newton steps end on a lower reach loss than 90 of Adam's on the whole (the same
    loss: hand-matching, obstacles, joint limits), and on none much higher (a hand held by an
    obstacle may end a little further)."""
    problem, cand = searched
    problem.contact_steps = 0
    problem.reach_steps = 0
    before, _, _ = finish(problem, cand, None)
    ends = {}
    for solver, steps in (("adam", 90), ("gauss_newton", 30)):
        problem.cfg = problem.cfg.with_overrides([f"search.reach_solver={solver}"])
        problem.reach_steps = steps
        offset = reach_grasp(problem, cand, before)
        ends[solver] = (_reach_loss(problem, before, offset), offset)
    (adam, _), (newton, offset) = ends["adam"], ends["gauss_newton"]
    assert (newton <= 1.1 * adam + 1e-4).all(), (adam, newton)
    assert float(newton.mean()) < float(adam.mean())
    assert torch.isfinite(offset).all()
    assert offset.shape == (len(cand), len(problem.reach_joints), 3)


def _reach_loss(problem, ev, offset) -> torch.Tensor:
    """(B,) the reach step's loss with the arm joints turned by ``offset``."""
    w, body = problem.weights, problem.body
    pose = ev.body_pose.detach().clone()
    pose[:, problem.reach_joints] += offset
    with torch.no_grad():
        out = body(
            pose,
            global_orient=ev.global_orient,
            right_hand_pose=ev.hand_rotmat,
            vertex_ids=problem.search_ids,
        )
        verts = out.vertices + ev.transl[:, None]
        target = ev.grasp_vertices[:, problem.hand_model_ids]
        apart = hand_match_loss(verts[:, problem.pos_hand], target, problem.hand_weights)
        inside = obstacle_intersection_loss(problem.obstacle_sd(verts))
        return w["hand_match"] * apart + w["obstacle_inter"] * inside + body.limits.penalty(pose)


@pytest.fixture(scope="module")
def mug_grasps(models):
    """The grasp prior's own hands around a mug from 8 directions, and what closes them."""
    prior = models.grasp_prior
    hand = models.body.make_hand_model()
    mug = load_object("mug")
    code = prior.prepare(mug.vertices, mug.faces)
    gen = torch.Generator().manual_seed(0)
    alpha = approach_frames(fibonacci_sphere(8), 2 * np.pi * torch.rand(8, generator=gen))
    with torch.no_grad():
        g = prior.decode(torch.zeros(8, prior.latent_dim), alpha, code)
    return hand, mug, g, ExactSDF([mug], margin_m=0.0)


def _far(p):  # no obstacles
    return p.new_ones(p.shape[:-1])


def _contact_penetration(hand, mug, g, fingers) -> np.ndarray:
    """(8, 2) the paper's object contact and penetration (%) of each hand."""
    with torch.no_grad():
        verts = hand(fingers, g.global_orient, g.transl).vertices.numpy()
    faces, ov = np.asarray(hand.faces), np.asarray(mug.vertices)
    return np.array([object_contact_penetration(ov, v, faces) for v in verts])


def test_contact_closes_grasp_fingers_onto_the_object(mug_grasps):
    """On the grasp prior's own hands around a mug (the body's hand on the grasp), closing the
    fingers raises the paper's object contact and keeps the penetration small."""
    hand, mug, g, sdf = mug_grasps
    s = Config().search
    closed = close_fingers(hand, g.hand_rotmat, g.global_orient, g.transl, sdf, _far, s, 30)
    with torch.no_grad():
        before = hand(g.hand_rotmat, g.global_orient, g.transl).vertices.numpy()
        after = hand(closed, g.global_orient, g.transl).vertices.numpy()
    cp0 = _contact_penetration(hand, mug, g, g.hand_rotmat)
    cp1 = _contact_penetration(hand, mug, g, closed)
    assert cp1[:, 0].mean() > 1.3 * cp0[:, 0].mean(), (cp0, cp1)
    assert cp1[:, 1].mean() < cp0[:, 1].mean() + 1.0
    # the wrist stays; fingers within the band close onto the mug by up to a few centimetres
    change = np.linalg.norm(after - before, axis=-1)
    assert change.max() < s.contact_band_m + 0.015 and change.mean() < 0.02
    # no steps, no change
    same = close_fingers(hand, g.hand_rotmat, g.global_orient, g.transl, sdf, _far, s, 0)
    assert torch.equal(same, g.hand_rotmat)


def test_object_vertices_are_kept_out_of_the_hand(mug_grasps):
    """The object-side term lowers the paper's object penetration (object vertices inside the
    hand) against the same step without it, and keeps most of the contact."""
    hand, mug, g, sdf = mug_grasps
    s = Config().search
    without = dataclasses.replace(s, w_contact_object_inside=0.0)
    args = (hand, g.hand_rotmat, g.global_orient, g.transl, sdf, _far)
    kept_out = _contact_penetration(hand, mug, g, close_fingers(*args, s, 30))
    let_in = _contact_penetration(hand, mug, g, close_fingers(*args, without, 30))
    assert kept_out[:, 1].mean() < 0.7 * let_in[:, 1].mean(), (kept_out, let_in)
    assert kept_out[:, 0].mean() > 0.6 * let_in[:, 0].mean(), (kept_out, let_in)


def test_the_reach_jacobian_rows_are_the_vertices_the_arm_moves(searched):
    """The Gauss-Newton reach's Jacobian has rows only for the vertices the arm joints move:
    turned arms (from searched poses, not only the rest pose) leave every other row where it
    was, bit for bit, and the hand's rows are among them."""
    problem, cand = searched
    moved = problem.reach_moved_rows
    assert set(problem.pos_hand.tolist()) <= set(moved.tolist())
    assert 0 < len(moved) < len(problem.search_ids)
    still = torch.ones(len(problem.search_ids), dtype=torch.bool)
    still[moved] = False
    with torch.no_grad():
        ev = problem.evaluate(cand, full=False)
        turned = ev.body_pose.clone()
        turn = torch.randn(
            len(cand), len(problem.reach_joints), 3, generator=torch.Generator().manual_seed(5)
        )
        turned[:, problem.reach_joints] += 0.3 * turn
        verts = [
            problem.body(p, global_orient=ev.global_orient, vertex_ids=problem.search_ids).vertices
            for p in (ev.body_pose, turned)
        ]
    assert torch.equal(verts[0][:, still], verts[1][:, still])
    assert (verts[0][:, moved] != verts[1][:, moved]).any(-1).float().mean() > 0.99


def test_closing_gives_the_same_fingers_on_one_thread_and_two(models):
    """The object-side term's repeated pairs sum in index order on any thread count: 24 hands
    around a small sphere (the grasp prior's 8, three times) make ~25k pairs (object point,
    nearest hand vertex), where indexing's backward added them by atomics on two threads, the
    two halves' shared rows in another order than one thread's (and varying)."""
    prior, hand = models.grasp_prior, models.body.make_hand_model()
    ball = load_object("spheresmall")
    gen = torch.Generator().manual_seed(0)
    alpha = approach_frames(fibonacci_sphere(8), 2 * np.pi * torch.rand(8, generator=gen))
    with torch.no_grad():
        g = prior.decode(
            torch.zeros(8, prior.latent_dim), alpha, prior.prepare(ball.vertices, ball.faces)
        )
    thrice = [t.repeat(3, *[1] * (t.dim() - 1)) for t in (g.hand_rotmat, g.global_orient, g.transl)]
    sdf, s = ExactSDF([ball], margin_m=0.0), Config().search

    def closed(threads: int) -> torch.Tensor:
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            return close_fingers(hand, *thrice, sdf, _far, s, 3)
        finally:
            torch.set_num_threads(before)

    one = closed(1)
    assert torch.equal(closed(2), one) and torch.equal(closed(2), one)

"""``grasp(scene, config) -> Result``: one scene from start to finish.

scene -> checks that need no model -> :class:`GraspProblem` (object encoded for the grasp
prior, obstacle distance grid, vertex subsets) -> checks against the obstacles -> a search
method (FLEX by default; ranking or CMA-ES for comparison) -> the kept candidates posed in
full and measured with the paper's metrics -> :class:`Result`.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import roma
import torch

from flexgrasp.config import BodyConfig, Config, SearchConfig
from flexgrasp.errors import ConfigError
from flexgrasp.metrics import (
    aggregate,
    hand_choice,
    instance_metrics,
    object_right_cm,
    pairwise_diversity_cm,
    two_hand_metrics,
)
from flexgrasp.models.body_shape import sample_population
from flexgrasp.posture import PostureModel, aggregate_posture, free_hand_ids, posture_measures
from flexgrasp.result import Result
from flexgrasp.scene import (
    MAX_REACH_HEIGHT_M,
    MEAN_ADULT_FLAT_REACH_M,
    Scene,
    check_object,
    check_surroundings,
    load_scene,
    needs_two_hands,
    validate_scene,
)
from flexgrasp.search.baselines import cmaes_search, ranking_search
from flexgrasp.search.finishing import finish
from flexgrasp.search.flex import draw_starts, flex_search, flex_search_joint
from flexgrasp.search.hands import mirror_result, object_right_at_start_cm, split_by_side
from flexgrasp.search.outcome import Progress, SearchOutcome
from flexgrasp.search.problem import LOSS_TERMS, GraspProblem, Models

#: search.method -> the function that runs it
SEARCH_FUNCTIONS = {"flex": flex_search, "ranking": ranking_search, "cmaes": cmaes_search}


def _infeasible(scene: Scene, reason: str, info: dict) -> Result:
    empty = np.zeros((0, 3), np.int64)
    return Result(
        scene=scene, faces=empty, hand_faces=empty, feasible=False, reason=reason, info=info
    )


def grasp(
    scene: Scene | str | Path,
    config: Config | None = None,
    models: Models | None = None,
    progress: Progress | None = None,
) -> Result:
    """Generate ``search.keep`` humans grasping the scene's object with the right hand.

    scene: a :class:`Scene` or a scene YAML path; config: defaults of the paper when None;
    models: preloaded models (reuse across scenes); progress: called with a dict per iteration
    (iter, survivors, best, median, per-term means). Never raises for a scene that cannot be
    solved: the result is marked infeasible with the reason. Ctrl-C during the search returns
    what it had (``result.interrupted``).
    """
    cfg = config or Config()
    cfg.check()
    scene = validate_scene(scene if isinstance(scene, Scene) else load_scene(scene))
    cfg = with_scene_body(cfg, scene)
    hand = cfg.search.hand or scene.hand or "right"
    if hand == "left":
        return _grasp_left(scene, cfg, models, progress)
    if hand == "auto" and needs_two_hands(scene):
        hand = "both"
    if hand == "auto":
        return _grasp_auto(scene, cfg, models, progress)
    if hand == "both":
        cfg = _two_handed(cfg)
    if cfg.body.population:
        return _grasp_population(scene, cfg, progress)
    s = cfg.search
    info = _info(cfg, hand)
    prepared = _prepare(scene, cfg, models, info)
    if isinstance(prepared, Result):
        return prepared
    problem = prepared
    t1 = time.perf_counter()
    outcome = SEARCH_FUNCTIONS[s.method](problem, progress)
    info["timings"]["search_s"] = round(time.perf_counter() - t1, 3)
    t2 = time.perf_counter()
    result = finalize(problem, outcome, info)
    info["timings"]["finalize_s"] = round(time.perf_counter() - t2, 3)
    info["timings"]["total_s"] = round(info["timings"]["prepare_s"] + time.perf_counter() - t1, 3)
    result.metrics["seconds_per_instance"] = info["timings"]["total_s"]
    return result


def _info(cfg: Config, hand: str) -> dict:
    s = cfg.search
    return {
        "method": s.method,
        "ablation": s.ablation,
        "seed": s.seed,
        "hand": hand,
        "config": cfg.to_dict(),
        "timings": {},
    }


def _prepare(scene: Scene, cfg: Config, models: Models | None, info: dict) -> GraspProblem | Result:
    """The checks, the models (``models`` when given) and the prepared problem, or the
    infeasible result saying why; ``info["timings"]["prepare_s"]`` from the models on."""
    # a body of its own shape is checked against its own reach once it is built
    shaped = cfg.body.is_set()
    hands = 2 if cfg.search.hand == "both" else 1
    reason = check_object(scene, None if shaped else MAX_REACH_HEIGHT_M, hands=hands)
    if reason is not None:
        return _infeasible(scene, reason, info)
    models = models or Models.load(cfg)
    if shaped:
        reason = check_object(scene, *_reach_of(models.body), hands=hands)
        if reason is not None:
            return _infeasible(scene, reason, info)
    t0 = time.perf_counter()
    torch.manual_seed(cfg.search.seed)
    problem = GraspProblem(scene, models, cfg)

    def obstacle_sd(points: np.ndarray) -> np.ndarray:
        p = torch.as_tensor(points, dtype=torch.float32, device=problem.device)
        return problem.obstacle_sd(p).cpu().numpy() + cfg.geometry.obstacle_margin_m

    reason = check_surroundings(scene, obstacle_sd, hands=hands)
    info["timings"]["prepare_s"] = round(time.perf_counter() - t0, 3)
    info["enclosed_pockets_m3"] = round(problem.enclosed_m3, 4)
    if reason is not None:
        return _infeasible(scene, reason, info)
    return problem


def _two_handed(cfg: Config) -> Config:
    """The configuration of a two-handed search (``search.hand`` = both, also where the scene
    asked for it), checked."""
    _check_mirrorable(cfg, "both")
    if cfg.search.method != "flex":
        raise ConfigError(
            f"search.hand=both needs search.method=flex (got {cfg.search.method}): the "
            "baselines draw one grasp per candidate"
        )
    if cfg.search.hand == "both":
        return cfg
    out = Config.from_dict(cfg.to_dict())
    out.set("search.hand", "both", "hand: both (the scene's, or auto for a large object)")
    return out


def _check_mirrorable(cfg: Config, hand: str) -> None:
    if cfg.models.backend != "anny":
        raise ConfigError(
            f"search.hand={hand} needs the anny backend for now (its mirror is checked; "
            "SMPL-X's native parameters have no left hand here yet): use models.backend=anny"
        )
    if cfg.body.population:
        raise ConfigError(f"search.hand={hand} with body.population is not supported yet")


def _grasp_left(
    scene: Scene, cfg: Config, models: Models | None, progress: Progress | None
) -> Result:
    """The right-hand search in the scene mirrored about the object's centre plane x = c,
    reflected back (:mod:`.hands`)."""
    _check_mirrorable(cfg, "left")
    plane = float(scene.object_center[0])
    inner = Config.from_dict(cfg.to_dict())
    inner.set("search.hand", "right", "the left hand's mirrored search")
    models = models or Models.load(inner)
    result = grasp(scene.mirrored(plane), inner, models=models, progress=progress)
    return mirror_result(result, scene, models.body, plane)


def _grasp_auto(
    scene: Scene, cfg: Config, models: Models | None, progress: Progress | None
) -> Result:
    """Both hands at once: the right hand's problem in the scene and the left hand's in its
    mirror image (:func:`_grasp_left`). The ``search.latents`` starting candidates are drawn
    as for one hand and shared out by the side the object lies on at each one's start
    (:func:`.hands.split_by_side`); one FLEX search whose pruning ranks them together
    (:func:`.flex.flex_search_joint`; the left's mapping MLP from ``search.seed + 1``); the
    kept humans merged best first, each with its ``hand``."""
    _check_mirrorable(cfg, "auto")
    s = cfg.search
    if s.method != "flex":
        raise ConfigError(
            f"search.hand=auto needs search.method=flex (got {s.method}): only FLEX ranks "
            "both hands' candidates together; run --hand right and --hand left instead"
        )
    if s.latents < 2:
        raise ConfigError("search.hand=auto shares search.latents out between the hands: use >= 2")
    plane = float(scene.object_center[0])

    def side(hand: str, latents: int, seed: int) -> Config:
        c = Config.from_dict(cfg.to_dict())
        c.set("search.hand", "right", f"the {hand} hand's search")
        c.search.latents, c.search.seed = latents, seed % 2**32
        return c

    right_cfg = side("right", s.latents, s.seed)
    info = _info(cfg, "auto")
    info["mirror_plane_x"] = plane
    models = models or Models.load(right_cfg)
    prepared = _prepare(scene, right_cfg, models, info)
    if isinstance(prepared, Result):
        return prepared
    t0 = time.perf_counter()
    # search.start_pool: each hand searches from the best of its share of the pool
    z, init = draw_starts(prepared, s.latents * s.start_pool)
    right, left = split_by_side(z, init, prepared.rest_hips_xy, scene.object_center[:2], plane)
    n_right = round(len(right[0]) / s.start_pool)
    left_cfg = side("left", s.latents - n_right, s.seed + 1)
    right_cfg.search.latents = n_right  # the prepared problem's own configuration
    # the mirror image has the scene's free space, so its checks are the scene's
    mirrored = GraspProblem(scene.mirrored(plane), models, left_cfg)
    info["timings"]["prepare_s"] = round(info["timings"]["prepare_s"] + time.perf_counter() - t0, 3)
    info["latents_per_hand"] = {"right": n_right, "left": s.latents - n_right}
    t1 = time.perf_counter()
    outcomes = flex_search_joint([prepared, mirrored], progress, starts=[right, left])
    info["timings"]["search_s"] = round(time.perf_counter() - t1, 3)
    t2 = time.perf_counter()
    results = []
    for problem, outcome, mirror in zip((prepared, mirrored), outcomes, (False, True), strict=True):
        if not len(outcome.candidates):
            continue
        one = finalize(problem, outcome, {"timings": {}})
        results.append(mirror_result(one, scene, models.body, plane) if mirror else one)
    if not results:  # no candidate at all (search.keep = 0 cannot be set; kept for safety)
        return _infeasible(scene, "the search kept no candidate", info)
    merged = merge_results(results, scene)
    info["timings"]["finalize_s"] = round(time.perf_counter() - t2, 3)
    for k, v in merged.info.get("timings", {}).items():
        info["timings"].setdefault(k, v)
    info["timings"]["total_s"] = round(info["timings"]["prepare_s"] + time.perf_counter() - t1, 3)
    first = results[0].info
    info.update(
        iterations=first["iterations"],
        joint_names=first["joint_names"],
        body_shape=first["body_shape"],
        history=first["history"],
        kept_per_hand={"right": len(outcomes[0].candidates), "left": len(outcomes[1].candidates)},
    )
    merged.info = info
    merged.metrics["seconds_per_instance"] = info["timings"]["total_s"]
    return merged


def _grasp_population(scene: Scene, cfg: Config, progress: Progress | None) -> Result:
    """``body.population`` shapes drawn (seeded by ``search.seed``), one search each: shape i
    keeps its share of ``search.keep`` and searches its share of ``search.latents`` (at least
    twice what it keeps), seed ``search.seed + i``; the results merged, best first. A shape
    that cannot reach the object contributes none (``info["population"]`` says why)."""
    n, s = cfg.body.population, cfg.search
    t0 = time.perf_counter()
    shapes = sample_population(n, s.seed)
    results = []
    for i, phenotype in enumerate(shapes):
        sub = Config.from_dict(cfg.to_dict())
        sub.body = BodyConfig()
        sub.models.phenotype = phenotype
        sub.search.keep = s.keep // n + (i < s.keep % n)
        sub.search.latents = max(math.ceil(s.latents / n), 2 * sub.search.keep)
        sub.search.ranking_draws = max(math.ceil(s.ranking_draws / n), sub.search.keep)
        sub.search.seed = (s.seed + i) % 2**32
        results.append(grasp(scene, sub, progress=progress))
    merged = merge_results(results, scene)
    merged.info.update(
        method=s.method,
        ablation=s.ablation,
        seed=s.seed,
        config=cfg.to_dict(),
        population=[
            {
                "shape": r.info.get("body_shape") or {"phenotype": p},
                "kept": len(r),
                "reason": r.reason,
            }
            for r, p in zip(results, shapes, strict=True)
        ],
    )
    merged.info["timings"]["total_s"] = round(time.perf_counter() - t0, 3)
    merged.metrics["seconds_per_instance"] = merged.info["timings"]["total_s"]
    return merged


def merge_results(results: list[Result], scene: Scene) -> Result:
    """One result of the samples of several (one scene, bodies of one topology), best first
    by loss; metrics re-aggregated over all of them; ``info["body_shapes"]`` per sample."""
    done = [r for r in results if len(r)]
    if not done:
        first = results[0]
        return _infeasible(scene, first.reason or "no sample", {"timings": {}})
    loss = np.concatenate([r.losses.get("search_total", r.losses["total"]) for r in done])
    order = np.argsort(loss, kind="stable")
    keys = set.intersection(*(set(r.arrays) for r in done))
    arrays = {k: np.concatenate([r.arrays[k] for r in done])[order] for k in keys}
    losses = {
        k: np.concatenate([r.losses[k] for r in done])[order]
        for k in set.intersection(*(set(r.losses) for r in done))
    }
    rows = [row for r in done for row in r.sample_metrics]
    rows = [rows[i] for i in order]
    shapes = [r.info.get("body_shape", {}) for r in done for _ in range(len(r))]
    metrics = aggregate(rows)
    metrics["div_samp_cm"] = pairwise_diversity_cm(arrays["vertices"])
    metrics.update(aggregate_posture(rows))
    metrics.update(hand_choice(rows))
    metrics.update(two_hand_metrics(rows))
    metrics["samples"] = len(rows)
    timings: dict[str, float] = {}
    for r in results:
        for k, v in r.info.get("timings", {}).items():
            timings[k] = round(timings.get(k, 0.0) + v, 3)
    feasible = any(r.feasible for r in done)
    return Result(
        scene=scene,
        faces=done[0].faces,
        hand_faces=done[0].hand_faces,
        arrays=arrays,
        losses=losses,
        sample_metrics=rows,
        metrics=metrics,
        feasible=feasible,
        reason=None if feasible else done[0].reason,
        interrupted=any(r.interrupted for r in results),
        info={
            "timings": timings,
            "joint_names": done[0].info.get("joint_names"),
            "body_shapes": [shapes[i] for i in order],
        },
    )


def with_scene_body(cfg: Config, scene: Scene) -> Config:
    """``cfg`` with the scene's ``body:`` values where the configuration sets none (a copy;
    ``cfg`` itself when the scene asks for nothing)."""
    unset = {
        k: getattr(cfg.body, k) == 0 if k == "population" else getattr(cfg.body, k) is None
        for k in scene.body
    }
    todo = {k: v for k, v in scene.body.items() if unset[k]}
    if not todo:
        return cfg
    out = Config.from_dict(cfg.to_dict())
    for key, value in todo.items():
        out.set(f"body.{key}", value, scene.source or scene.name)
    out.check()
    return out


def _reach_of(body) -> tuple[float, str]:
    """(the highest lowest point of an object this body reaches (m), who it is, in words)."""
    flat = PostureModel.for_body(body).flat_reach_m
    shape = body.shape_summary()
    who = "this body"
    if "height_m" in shape:
        who = f"this body ({shape['height_m']:.2f} m tall, {shape['age_years']:.0f} years)"
    return MAX_REACH_HEIGHT_M * flat / MEAN_ADULT_FLAT_REACH_M, who


def _free_hand_furniture_m(problem: GraspProblem, verts: np.ndarray) -> np.ndarray | None:
    """(K, V, 3) final bodies -> (K,) their free (left) hand's distance to the furniture (m);
    None for two-handed grasps (no hand is free) or a scene without furniture."""
    if problem.two_handed or problem.obstacle_exact is None or not len(verts):
        return None
    hand = free_hand_ids(problem.body.skeleton)
    d = problem.obstacle_exact.unsigned_distance(verts[:, hand].reshape(-1, 3))
    return d.reshape(len(verts), -1).min(1)


def finalize(problem: GraspProblem, outcome: SearchOutcome, info: dict) -> Result:
    """Pose the kept candidates in full (all body and hand vertices; lowest vertex on the
    floor), compute their losses on all vertices and the paper's metrics."""
    cfg, s = problem.cfg, problem.cfg.search
    c = outcome.candidates
    ev, searched, timings = finish(problem, c, s.grasp_refine_iters)
    info["timings"].update(timings)
    verts = ev.vertices.cpu().numpy()
    hand_verts = ev.grasp_vertices.cpu().numpy()
    body, vs = problem.body, problem.body.vertex_sets
    residual = np.linalg.norm(verts[:, vs.right_hand] - hand_verts[:, vs.hand_vertex_ids], axis=-1)
    hand_residual = residual.mean(1)
    left_residual = None
    if problem.two_handed:  # the body's left hand on the left grasp's mirrored hand
        left_verts = ev.left_grasp_vertices.cpu().numpy()
        left_body = verts[:, problem.mirror_vertex[vs.right_hand]]
        left_residual = np.linalg.norm(left_body - left_verts[:, vs.hand_vertex_ids], axis=-1).mean(
            1
        )
    total = searched.cpu().numpy()
    finished = ev.total.cpu().numpy()
    finite = np.isfinite(total) & np.isfinite(finished) & np.isfinite(verts).all((1, 2))
    # best first by the search's loss on all vertices (the search ranked them on its subsets),
    # before the finishing steps: they polish the chosen humans, they do not choose
    finite = np.flatnonzero(finite)[np.argsort(total[finite], kind="stable")]
    object_vertices = np.asarray(problem.scene.object_mesh.vertices)
    agg, rows = instance_metrics(
        verts[finite],
        body.faces,
        object_vertices,
        problem.obstacle_exact,
        hand_residual[finite],
        sigma=cfg.eval.sigma,
    )
    posture = posture_measures(
        verts[finite],
        ev.joints.cpu().numpy()[finite],
        PostureModel.for_body(body),
        float(problem.scene.object_center[2]),
        free_arm=not problem.two_handed,
        free_hand_furniture_m=_free_hand_furniture_m(problem, verts[finite]),
    )
    sides = _object_side_cm(problem, ev.joints.cpu().numpy()[finite], outcome, finite)
    for row, pose_row, side in zip(rows, posture, sides, strict=True):
        row.update(pose_row)
        row.update(side)
        row["feasible"] = bool(row["hand_match_mm"] <= s.max_hand_residual_mm)
        row["hand"] = "right"
    if left_residual is not None:
        for row, mm in zip(rows, left_residual[finite] * 1000, strict=True):
            row["left_hand_match_mm"] = float(mm)
            row["feasible"] = bool(row["feasible"] and mm <= s.max_hand_residual_mm)
            row["hand"] = "both"
    agg.update(aggregate_posture(posture))
    agg.update(hand_choice(rows))
    agg.update(two_hand_metrics(rows))
    # every orientation axis-angle (radians), as body_pose and right_hand_pose
    arrays = {
        "body_pose": ev.body_pose,
        "global_orient": roma.rotmat_to_rotvec(ev.global_orient),
        "transl": ev.transl,
        "right_hand_pose": ev.hand_pose,
        # the free hand at rest, or the left grasp's fingers
        "left_hand_pose": torch.zeros_like(ev.hand_pose)
        if ev.left_hand_pose is None
        else ev.left_hand_pose,
        "vertices": ev.vertices,
        "hand_vertices": ev.grasp_vertices,
        "grasp_orient": roma.rotmat_to_rotvec(ev.grasp_orient),
        "joints": ev.joints,
        "grasp_transl": ev.grasp_transl,
        "alpha": c.alpha,
        "pose_latent": c.pose_latent,
        "grasp_latent": c.grasp_latent,
    }
    if problem.two_handed:
        arrays["left_hand_vertices"] = ev.left_grasp_vertices
        arrays["left_grasp_orient"] = roma.rotmat_to_rotvec(ev.left_grasp_orient)
        arrays["left_grasp_transl"] = ev.left_grasp_transl
    native = body.native_parameters(ev.body_pose, ev.global_orient, ev.transl, ev.hand_pose)
    arrays.update({f"{cfg.models.backend}_{k}": v for k, v in native.items()})
    arrays = {k: v.detach().cpu().numpy()[finite].astype(np.float32) for k, v in arrays.items()}
    losses = {k: ev.terms[k].cpu().numpy()[finite] for k in LOSS_TERMS}
    losses["total"] = ev.total.cpu().numpy()[finite]
    losses["search_total"] = total[finite]  # the ranking loss: ascending
    feasible = any(r["feasible"] for r in rows)
    reason = None
    if not rows:
        reason = "the search produced no finite candidate (numerical failure)"
        feasible = False
    elif not feasible:
        reason = _unjoined_reason(closest_apart_mm(rows), outcome, cfg)
    agg["seconds_per_instance"] = None  # filled in by grasp() once the timing is known
    step = max(1, len(outcome.history) // 100)
    info = {
        **info,
        "iterations": outcome.iterations,
        "joint_names": list(body.joint_names),
        "body_shape": body.shape_summary(),
        "history": outcome.history[::step] + outcome.history[-1:],
    }
    return Result(
        scene=problem.scene,
        faces=np.asarray(body.faces),
        hand_faces=np.asarray(body.make_hand_model().faces),
        arrays=arrays,
        losses=losses,
        sample_metrics=rows,
        metrics={**agg, "samples": len(rows)},
        feasible=feasible,
        reason=reason,
        interrupted=outcome.interrupted,
        info=info,
    )


def _object_side_cm(
    problem: GraspProblem, joints: np.ndarray, outcome: SearchOutcome, order: np.ndarray
) -> list[dict[str, float]]:
    """Per kept human (joints (K, J, 3), in ``order`` of the outcome's candidates): how far
    the object lies to its right (cm, negative: left), at the end and, where the search
    method recorded the starting values, at the start (:func:`.hands.object_right_at_start_cm`)."""
    sk = problem.body.skeleton
    obj = np.asarray(problem.scene.object_center[:2], np.float64)
    hips = joints[:, [sk.joints[f"hip.{s}"] for s in "LR"], :2].astype(np.float64)
    at_end = object_right_cm(hips.mean(1), hips[:, 1] - hips[:, 0], obj)
    out = [{"object_right_cm": float(v)} for v in at_end]
    if outcome.start is None or not len(out):
        return out
    start = outcome.start.index(torch.as_tensor(order, device=outcome.start.yaw.device))
    at_start = object_right_at_start_cm(start.transl_xy, start.yaw, problem.rest_hips_xy, obj)
    for row, v in zip(out, at_start, strict=True):
        row["start_object_right_cm"] = float(v)
    return out


def closest_apart_mm(rows: list[dict]) -> float:
    """The smallest hand-to-grasp residual (mm) among samples' ``rows``; a two-handed sample
    counts its farther hand (it joins only with both)."""
    return min(max(r["hand_match_mm"], r.get("left_hand_match_mm", 0.0)) for r in rows)


def _unjoined_reason(best_mm: float, outcome: SearchOutcome, cfg: Config) -> str:
    """Why no sample counts: what was measured, and what to try. A search lighter than the
    paper's may simply not have converged; at the paper's size the scene is the likelier
    cause."""
    s, paper = cfg.search, SearchConfig()
    said = (
        f"no sample joins the body's hand to the grasp: the closest were {best_mm:.0f} mm apart "
        f"(search.max_hand_residual_mm = {s.max_hand_residual_mm:g})"
    )
    if s.method == "flex" and (s.iters < paper.iters or s.latents < paper.latents):
        return (
            f"{said} after {outcome.iterations} iterations of {s.latents} latents: the search "
            f"has probably not converged; try more --iters or --latents (the paper: "
            f"{paper.iters} of {paper.latents}). The samples are kept (preview.png)"
        )
    return (
        f"{said}: the object is probably out of reach or blocked by obstacles; the samples "
        "are kept (preview.png)"
    )


__all__ = ["SEARCH_FUNCTIONS", "finalize", "grasp"]

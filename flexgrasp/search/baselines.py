"""The search methods FLEX is compared with (supplement, "Choice of Optimization
Framework"): ranking random candidates, and CMA-ES (the ``cmaes`` package). Both search the
same variables with the same losses and return the same :class:`SearchOutcome`."""

from __future__ import annotations

import math

import numpy as np
import torch

from flexgrasp.search.flex import (
    MappingNet,
    Progress,
    SearchOutcome,
    candidates_from,
    initial_state,
    loss_weights,
    mapping_heads,
    report,
)
from flexgrasp.search.problem import Candidates, GraspProblem


def _finish(problem: GraspProblem, cand: Candidates, history, interrupted, iters) -> SearchOutcome:
    s = problem.cfg.search
    with torch.no_grad():
        ev = problem.evaluate(cand, refine_iters=s.grasp_refine_iters,
                              weights=loss_weights(problem.cfg),
                              use_ground_prior=s.ablation != "no_pose_ground")  # fmt: skip
    total = torch.where(torch.isfinite(ev.total), ev.total, torch.full_like(ev.total, math.inf))
    order = torch.argsort(total)[: s.keep]
    return SearchOutcome(cand.index(order), total[order], history, interrupted, iters)


def ranking_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """Draw ``search.ranking_draws`` candidates from FLEX's starting distribution (random z
    through the random mapping MLP, starting positions), rank them by the loss, keep the best."""
    cfg = problem.cfg
    s = cfg.search
    gen = torch.Generator().manual_seed(s.seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(s.seed)
        net = MappingNet(s.z_dim, s.hidden, mapping_heads(problem, cfg)).to(problem.device)
    weights, use_pgp = loss_weights(cfg), s.ablation != "no_pose_ground"
    best: Candidates | None = None
    best_loss = torch.empty(0)
    history, interrupted, done = [], False, 0
    try:
        while done < s.ranking_draws:
            n = min(s.latents, s.ranking_draws - done)
            z = torch.randn(n, s.z_dim, generator=gen).to(problem.device)
            with torch.no_grad():
                cand = candidates_from(net(z), initial_state(problem, n, gen))
                loss = problem.evaluate(cand, refine_iters=0, weights=weights,
                                        use_ground_prior=use_pgp).total  # fmt: skip
            loss = torch.where(torch.isfinite(loss), loss, torch.full_like(loss, math.inf))
            pool = cand if best is None else Candidates.cat([best, cand])
            pool_loss = torch.cat([best_loss.to(loss), loss])
            order = torch.argsort(pool_loss)[: s.keep]
            best, best_loss = pool.index(order), pool_loss[order]
            done += n
            report(history, progress, done, best_loss)
    except KeyboardInterrupt:
        interrupted = True
    if best is None:
        raise KeyboardInterrupt
    return _finish(problem, best, history, interrupted, done)


def _pack(c: Candidates) -> torch.Tensor:
    return torch.cat([c.pose_latent, c.grasp_latent, c.alpha, c.transl_xy, c.yaw[:, None],
                      c.pitch_roll], 1)  # fmt: skip


def _unpack(x: torch.Tensor, dv: int, dw: int) -> Candidates:
    i = 0
    parts = []
    for size in (dv, dw, 3, 2, 1, 2):
        parts.append(x[:, i : i + size])
        i += size
    v, w, a, t, yaw, pr = parts
    return Candidates(v, w, a, t, yaw[:, 0], pr)


def cmaes_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """``search.keep`` independent CMA-ES runs over the candidate variables, each from its own
    FLEX starting candidate, ``search.cmaes_population`` per generation (all runs' populations
    evaluated as one batch) for ``search.cmaes_generations``; the best of each run is kept.

    Variables are searched in units that make sigma = 1 a sensible step: pose latent 1, angles
    0.5 rad, pelvis 0.2 m; the grasp latent only where ``scale_grasp_latent`` > 0 and pitch
    and roll only without the pose-ground prior (else those dimensions are fixed at zero).
    """
    from cmaes import CMA

    cfg = problem.cfg
    s = cfg.search
    dv, dw = problem.pose_dim, problem.grasp_dim
    gen = torch.Generator().manual_seed(s.seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(s.seed)
        net = MappingNet(s.z_dim, s.hidden, mapping_heads(problem, cfg)).to(problem.device)
    with torch.no_grad():
        z = torch.randn(s.keep, s.z_dim, generator=gen).to(problem.device)
        start = candidates_from(net(z), initial_state(problem, s.keep, gen))
    x0 = _pack(start).cpu().double()
    w_unit = 1.0 if s.scale_grasp_latent > 0 else 0.0
    pr_unit = 0.5 if s.ablation == "no_pose_ground" else 0.0
    unit = torch.cat([torch.ones(dv), torch.full((dw,), w_unit), torch.full((3,), 0.5),
                      torch.full((2,), 0.2), torch.full((1,), 0.5),
                      torch.full((2,), pr_unit)]).double()  # fmt: skip
    if s.ablation == "no_grasp_opt":
        unit[dv : dv + dw + 3] = 0
    elif s.ablation == "no_pose_opt":
        unit[:dv] = 0
    free = torch.nonzero(unit > 0).squeeze(1)
    runs = [CMA(mean=np.zeros(len(free)), sigma=1.0, population_size=s.cmaes_population,
                seed=s.seed * 1000 + r) for r in range(s.keep)]  # fmt: skip
    weights, use_pgp = loss_weights(cfg), s.ablation != "no_pose_ground"
    best_x = x0.clone()
    best_loss = torch.full((s.keep,), math.inf, dtype=torch.float64)
    history, interrupted, g = [], False, 0
    try:
        for g in range(s.cmaes_generations):
            asked = [[run.ask() for _ in range(run.population_size)] for run in runs]
            y = np.asarray(asked)  # (runs, pop, free)
            x = x0[:, None].repeat(1, y.shape[1], 1)
            x[:, :, free] = x[:, :, free] + torch.from_numpy(y) * unit[free]
            flat = x.reshape(-1, x.shape[-1]).float().to(problem.device)
            cand = _unpack(flat, dv, dw)  # frozen variables have unit 0: they stay at x0
            with torch.no_grad():
                loss = problem.evaluate(cand, refine_iters=0, weights=weights,
                                        use_ground_prior=use_pgp).total.double().cpu()  # fmt: skip
            loss = torch.where(torch.isfinite(loss), loss, torch.full_like(loss, 1e9))
            loss = loss.reshape(len(runs), -1)
            for r, run in enumerate(runs):
                run.tell([(y[r, i], float(loss[r, i])) for i in range(y.shape[1])])
                i = int(torch.argmin(loss[r]))
                if loss[r, i] < best_loss[r]:
                    best_loss[r], best_x[r] = loss[r, i], x[r, i]
            report(history, progress, g, best_loss)
    except KeyboardInterrupt:
        interrupted = True
    cand = _unpack(best_x.float().to(problem.device), dv, dw)
    return _finish(problem, cand, history, interrupted, g + 1 if history else 0)

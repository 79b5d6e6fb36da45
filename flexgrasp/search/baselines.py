"""The search methods FLEX is compared with (supplement, "Choice of Optimization
Framework"): ranking random candidates, and CMA-ES (the ``cmaes`` package). Both search the
same variables with the same losses and return the same :class:`SearchOutcome`."""

from __future__ import annotations

import math

import numpy as np
import torch

from flexgrasp.search.outcome import Progress, SearchOutcome, finish, finite_or_inf, report
from flexgrasp.search.problem import Candidates, GraspProblem
from flexgrasp.search.start import candidates_from, initial_state, seeded_mapping_net

#: the candidate variables in the order CMA-ES packs them into one vector
_PACKED = ("pose_latent", "grasp_latent", "alpha", "transl_xy", "yaw", "pitch_roll")


def ranking_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """Draw ``search.ranking_draws`` candidates from FLEX's starting distribution (random z
    through the random mapping MLP, starting positions), rank them by the loss, keep the best."""
    s = problem.cfg.search
    gen = torch.Generator().manual_seed(s.seed)
    net = seeded_mapping_net(problem)
    best: Candidates | None = None
    best_loss = torch.empty(0)
    history, interrupted, done = [], False, 0
    try:
        while done < s.ranking_draws:
            n = min(s.latents, s.ranking_draws - done)
            z = torch.randn(n, s.z_dim, generator=gen).to(problem.device)
            with torch.no_grad():
                cand = candidates_from(net(z), initial_state(problem, n, gen))
                loss = finite_or_inf(problem.evaluate(cand, refine_iters=0).total)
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
    return finish(problem, best, history, interrupted, done)


def _sizes(problem: GraspProblem) -> dict[str, int]:
    return {
        "pose_latent": problem.pose_dim,
        "grasp_latent": problem.grasp_dim,
        "alpha": 3,
        "transl_xy": 2,
        "yaw": 1,
        "pitch_roll": 2,
    }


def _pack(c: Candidates) -> torch.Tensor:
    return torch.cat(
        [c.pose_latent, c.grasp_latent, c.alpha, c.transl_xy, c.yaw[:, None], c.pitch_roll], 1
    )


def _unpack(x: torch.Tensor, sizes: dict[str, int]) -> Candidates:
    parts, i = {}, 0
    for name in _PACKED:
        parts[name] = x[:, i : i + sizes[name]]
        i += sizes[name]
    parts["yaw"] = parts["yaw"][:, 0]
    return Candidates(**parts)


def _units(problem: GraspProblem) -> torch.Tensor:
    """Step size of each packed variable at sigma = 1: pose latent 1, angles 0.5 rad, pelvis
    0.2 m; 0 (never moved) for the grasp latent where ``scale_grasp_latent`` is 0, for pitch
    and roll under the pose-ground prior, and for what the ablation freezes."""
    s = problem.cfg.search
    unit = {
        "pose_latent": 1.0,
        "grasp_latent": 1.0 if s.scale_grasp_latent > 0 else 0.0,
        "alpha": 0.5,
        "transl_xy": 0.2,
        "yaw": 0.5,
        "pitch_roll": 0.0 if problem.use_ground_prior else 0.5,
    }
    for name in problem.frozen:
        unit[name] = 0.0
    sizes = _sizes(problem)
    return torch.cat([torch.full((sizes[n],), unit[n]) for n in _PACKED]).double()


def cmaes_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """``search.keep`` independent CMA-ES runs over the candidate variables, each from its own
    FLEX starting candidate, ``search.cmaes_population`` per generation (all runs' populations
    evaluated as one batch) for ``search.cmaes_generations``; the best of each run is kept.
    Variables are searched in the units of :func:`_units`.
    """
    from cmaes import CMA  # here: ~0.7 s of import that FLEX's workers never need

    s = problem.cfg.search
    sizes = _sizes(problem)
    gen = torch.Generator().manual_seed(s.seed)
    net = seeded_mapping_net(problem)
    with torch.no_grad():
        z = torch.randn(s.keep, s.z_dim, generator=gen).to(problem.device)
        start = candidates_from(net(z), initial_state(problem, s.keep, gen))
    x0 = _pack(start).cpu().double()
    unit = _units(problem)
    free = torch.nonzero(unit > 0).squeeze(1)
    runs = [
        CMA(
            mean=np.zeros(len(free)),
            sigma=1.0,
            population_size=s.cmaes_population,
            seed=(s.seed * 1000 + r) % 2**32,  # numpy seeds are 32-bit
        )
        for r in range(s.keep)
    ]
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
            cand = _unpack(flat, sizes)  # frozen variables have unit 0: they stay at x0
            with torch.no_grad():
                loss = problem.evaluate(cand, refine_iters=0).total.double().cpu()
            # CMA-ES needs finite values to rank its population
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
    cand = _unpack(best_x.float().to(problem.device), sizes)
    return finish(problem, cand, history, interrupted, g + 1 if history else 0)


__all__ = ["cmaes_search", "ranking_search"]

"""FLEX: full-body latent exploration (paper section 4 and supplement).

Adam optimizes the latents z (lr 1e-3) and the mapping MLP (lr 1e-4, :mod:`.start`) while
every prior stays frozen. The worst half is dropped at the pruning iterations (500 -> 16 by
iteration 300); the survivors' latents keep being optimized (their Adam state moves with
them; the official code's defect, a new latent tensor the optimizer never sees, is not
reproduced). The learning rates drop by 5 at iteration 300. Two-handed searches stop pruning at
``search.two_hand_final_pool`` times ``search.keep`` and keep the best ``search.keep`` after
the last iteration.

:func:`flex_search_joint` runs one search over several problems at once (``search.hand=auto``:
the scene and its mirror image, one per hand): each problem has its own latents, mapping MLP
and starting states, and every pruning ranks all candidates together, so a hand keeps the
candidates that earn it. With one problem it is :func:`flex_search`, draw for draw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from flexgrasp.search.outcome import (
    Progress,
    SearchOutcome,
    finish_joint,
    finite_or_inf,
    report,
)
from flexgrasp.search.problem import LOSS_TERMS, Candidates, GraspProblem
from flexgrasp.search.split import StepSplit
from flexgrasp.search.start import InitialState, candidates_from, initial_state, seeded_mapping_net


def _shrink_param(opt: torch.optim.Optimizer, old: nn.Parameter, idx: torch.Tensor):
    """A parameter holding the rows ``idx`` of ``old``, taking its place in the optimizer
    together with the matching rows of Adam's moments."""
    new = nn.Parameter(old.detach()[idx].clone())
    for group in opt.param_groups:
        group["params"] = [new if p is old else p for p in group["params"]]
    state = opt.state.pop(old, None)
    if state:
        opt.state[new] = {
            k: (v[idx].clone() if torch.is_tensor(v) and v.shape[:1] == old.shape[:1] else v)
            for k, v in state.items()
        }
    return new


@dataclass
class _Track:
    """One problem's share of a search: its latents z (B, Dz), mapping MLP, starting states
    and starting candidates, and the losses (B,) of its candidates at the last step."""

    problem: GraspProblem
    z: nn.Parameter
    net: nn.Module
    init: InitialState
    start: Candidates
    last: torch.Tensor

    def candidates(self) -> Candidates:
        return self.problem.freeze(candidates_from(self.net(self.z), self.init), self.start)

    def keep(self, idx: torch.Tensor, opt: torch.optim.Optimizer) -> None:
        self.z = _shrink_param(opt, self.z, idx)
        self.init, self.start = self.init.index(idx), self.start.index(idx)
        self.last = self.last[idx]


def draw_starts(problem: GraspProblem, count: int) -> tuple[torch.Tensor, InitialState]:
    """The latents z (count, Dz) and starting states FLEX draws for ``problem`` from its
    ``search.seed``: the first ``count`` of its own draws when ``count`` is its
    ``search.latents``."""
    s = problem.cfg.search
    gen = torch.Generator().manual_seed(s.seed)
    z = torch.randn(count, s.z_dim, generator=gen)
    return z, initial_state(problem, count, gen)


#: starts judged per forward pass in :func:`best_starts` (the memory of a search step at the
#: paper's N, whatever the pool)
_START_CHUNK = 512


def best_starts(
    problem: GraspProblem,
    net: nn.Module,
    z: torch.Tensor,
    init: InitialState,
    count: int,
) -> tuple[torch.Tensor, InitialState]:
    """The ``count`` starts of ``z`` (B, Dz) and ``init`` (through the mapping MLP ``net``)
    with the lowest loss as they stand, before any step, in their draw order
    (``search.start_pool``: forward passes of ``_START_CHUNK`` candidates, no gradients)."""
    if count >= len(z):
        return z, init
    totals = []
    with torch.no_grad():
        for i in range(0, len(z), _START_CHUNK):
            part = slice(i, i + _START_CHUNK)
            c = candidates_from(net(z[part].to(problem.device)), init.index(part))
            totals.append(finite_or_inf(problem.evaluate(c).total).cpu())
    best = torch.argsort(torch.cat(totals), stable=True)[:count]
    best = torch.sort(best).values
    return z[best], init.index(best.to(init.yaw.device))


def _track(problem: GraspProblem, start: tuple[torch.Tensor, InitialState] | None = None) -> _Track:
    """The starting state of one problem: ``start`` (z, states), else ``search.latents``
    times ``search.start_pool`` drawn from its ``search.seed`` alone, of which the best
    ``search.latents`` (:func:`best_starts`); the mapping MLP always from its seed."""
    s, dev = problem.cfg.search, problem.device
    net = seeded_mapping_net(problem)
    z, init = start if start is not None else draw_starts(problem, s.latents * s.start_pool)
    z, init = best_starts(problem, net, z, init, s.latents)
    z = nn.Parameter(z.to(dev))
    with torch.no_grad():
        start = candidates_from(net(z), init).detach()
    return _Track(problem, z, net, init, start, torch.zeros(len(z), device=dev))


def flex_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """Run FLEX on ``problem`` with its configuration; returns the best ``keep`` candidates.

    Ctrl-C stops the iterations; the candidates reached so far are returned (interrupted)."""
    return flex_search_joint([problem], progress)[0]


def flex_search_joint(
    problems: list[GraspProblem],
    progress: Progress | None = None,
    starts: list[tuple[torch.Tensor, InitialState]] | None = None,
) -> list[SearchOutcome]:
    """FLEX over several problems at once (the iteration schedule, learning rates and
    ``search.keep`` of the first; each its own ``search.latents`` and ``search.seed``, or
    its latents and starting states in ``starts``). Pruning and the final choice of ``keep``
    rank the candidates of all problems together; returns one outcome per problem, holding
    that problem's share of the kept (maybe none)."""
    s = problems[0].cfg.search
    tracks = [_track(p, None if starts is None else starts[i]) for i, p in enumerate(problems)]
    # fused: one kernel per parameter (0.1-0.2 against ~0.6 ms a step on the CPU, where each
    # of Adam's ~10 element-wise ops per parameter is dispatched on its own)
    opt = torch.optim.Adam(
        [{"params": [t.z], "lr": s.lr_z} for t in tracks]
        + [{"params": list(t.net.parameters()), "lr": s.lr_mlp} for t in tracks],
        fused=True,
    )
    prune = sorted(set(s.prune_iters))
    # the pruning stops at this many; finish_joint keeps the best search.keep at the end
    pool = s.keep * problems[0].final_pool
    history: list[dict] = []
    interrupted, it = False, 0
    # each step's candidates shared out over forked processes, one per core (bitwise the
    # same result: split.py)
    split = StepSplit(problems, s.step_processes, s.split_min_candidates)
    try:
        for it in range(s.iters):
            if it == s.lr_drop_iter:
                for group in opt.param_groups:
                    group["lr"] /= s.lr_drop_factor
            total = sum(len(t.last) for t in tracks)
            if it in prune and total > pool:
                n_keep = max(pool, math.ceil(total / 2))
                chosen = torch.argsort(torch.cat([t.last for t in tracks]))[:n_keep]
                sizes, offset = [len(t.last) for t in tracks], 0
                for t, size in zip(tracks, sizes, strict=True):
                    mine = chosen[(chosen >= offset) & (chosen < offset + size)]
                    t.keep(torch.sort(mine - offset).values, opt)
                    offset += size
                split.shrink_to([len(t.last) for t in tracks])
            refine = s.grasp_refine_iters if it >= s.grasp_refine_from_iter else 0
            opt.zero_grad(set_to_none=True)
            sums = None  # (terms,) the progress row's sums: one stack a step, not one per term
            count = 0
            for i, t in enumerate(tracks):
                if not len(t.last):
                    continue
                # two hands: every body vertex at the end (GraspProblem.full_body_iters)
                full = it >= s.iters - t.problem.full_body_iters
                total, term_matrix = split.step(i, t.candidates(), refine, full)
                finite = torch.isfinite(total)
                t.last = finite_or_inf(total)
                count += int(finite.sum())
                terms = term_matrix[finite].sum(0)
                sums = terms if sums is None else sums + terms
            for group in opt.param_groups:
                for p in group["params"]:
                    if p.grad is not None:
                        p.grad.nan_to_num_(0.0, 0.0, 0.0)
            opt.step()
            values = (sums / count).tolist() if count else [math.nan] * len(LOSS_TERMS)
            means = dict(zip(LOSS_TERMS, values, strict=True))
            report(history, progress, it, torch.cat([t.last for t in tracks]), means)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        split.close()
    # the candidates as they are now (after the last step)
    with torch.no_grad():
        final = [(t.problem, t.candidates(), t.start) for t in tracks]
    return finish_joint(final, history, interrupted, iterations=it + 1 if history else 0)


__all__ = ["best_starts", "draw_starts", "flex_search", "flex_search_joint"]

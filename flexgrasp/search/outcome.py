"""What a search method hands back, and the steps every method ends with."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from flexgrasp.search.problem import Candidates, GraspProblem

#: called with one row per iteration: iter, survivors, best, median and per-term means
Progress = Callable[[dict], None]


@dataclass
class SearchOutcome:
    """The kept candidates (K) sorted by loss, and how the search went."""

    candidates: Candidates
    losses: torch.Tensor  # (K,)
    history: list[dict] = field(default_factory=list)  # per iteration: best/median/survivors
    interrupted: bool = False
    iterations: int = 0
    #: the kept candidates' starting values (K), where the search method records them
    start: Candidates | None = None


def finite_or_inf(losses: torch.Tensor) -> torch.Tensor:
    """Losses (B,) with NaN and infinities replaced by +inf, so that they rank last."""
    return torch.where(torch.isfinite(losses), losses, torch.full_like(losses, math.inf))


def report(
    history: list[dict],
    progress: Progress | None,
    it: int,
    losses: torch.Tensor,
    terms: dict[str, torch.Tensor] | None = None,
) -> None:
    """Append a progress row (iteration, survivors, best and median loss, term means)."""
    row = {
        "iter": it,
        "survivors": len(losses),
        "best": float(losses.min()),
        "median": float(losses.median()),
    }
    for k, v in (terms or {}).items():
        row[k] = float(v)
    history.append(row)
    if progress is not None:
        progress(row)


def finish(
    problem: GraspProblem,
    candidates: Candidates,
    history: list[dict],
    interrupted: bool,
    iterations: int,
    start: Candidates | None = None,
) -> SearchOutcome:
    """The end of every search: evaluate the final candidates with the grasp prior's full
    refinement, rank them (non-finite last) and keep the best ``search.keep``."""
    final = [(problem, candidates, start)]
    return finish_joint(final, history, interrupted, iterations)[0]


def finish_joint(
    final: list[tuple[GraspProblem, Candidates, Candidates | None]],
    history: list[dict],
    interrupted: bool,
    iterations: int,
) -> list[SearchOutcome]:
    """:func:`finish` over several problems' (problem, candidates, their starting values):
    the best ``search.keep`` of the first problem's configuration among all of them, ranked
    together; one outcome per problem with its share (maybe none), sorted by loss."""
    keep = final[0][0].cfg.search.keep
    totals = []
    for problem, candidates, _ in final:
        if not len(candidates):
            totals.append(torch.zeros(0))
            continue
        # two hands: ranked as their last iterations saw them, on every vertex
        full = problem.full_body_iters > 0
        with torch.no_grad():
            ev = problem.evaluate(
                candidates, refine_iters=problem.cfg.search.grasp_refine_iters, full=full
            )
        totals.append(finite_or_inf(ev.total).cpu())
    chosen = torch.argsort(torch.cat(totals))[:keep]
    outcomes, offset = [], 0
    for (_, candidates, start), total in zip(final, totals, strict=True):
        mine = chosen[(chosen >= offset) & (chosen < offset + len(total))] - offset
        offset += len(total)
        mine = mine.to(candidates.yaw.device)
        outcomes.append(
            SearchOutcome(
                candidates.index(mine),
                total.to(candidates.yaw.device)[mine],
                history,
                interrupted,
                iterations,
                None if start is None else start.index(mine),
            )
        )
    return outcomes


__all__ = ["Progress", "SearchOutcome", "finish", "finish_joint", "finite_or_inf", "report"]

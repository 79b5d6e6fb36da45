"""A search step's candidates shared out over forked processes, one per core.

Why: a step is ~2,000 small torch operations and a few Warp launches, most too small for
torch's threads to split, each parallel region paying a wake-up and a barrier. On two
cores a step of 128 candidates took as long on two threads as on one (66-74 ms), while two
processes, each stepping its own rows on one thread, run side by side at the speed of one
alone: the step's fixed cost (~25 ms) is paid once per process, in parallel.

How: the helpers are forks of the searching process, taken at the first step large enough
to split (:attr:`StepSplit.parts`), so they hold the prepared problem (models, distance
grids) without building anything. At each step the parent sends every helper its rows of
the candidates (detached), evaluates its own rows, and collects the helpers' losses and
the gradients with respect to their rows; one backward from the candidates then carries
all the rows' gradients into the latents and the mapping MLP, as one process would. On one
thread the evaluation is row by row the same arithmetic whatever the batch, parts beginning
at multiples of :data:`ROW_ALIGN` (tests/test_split.py); so is it on two threads up to a few
hundred candidates. A split search therefore gives bitwise the result of one process on one
thread, and of one process on two threads where no batch is larger (the fast preset's 128);
at the paper's 500, two threads in one process split a reduction of the obstacle term
between them and round otherwise.

The helpers run where ``fork`` does (Linux), on the CPU, where this process has two torch
threads or more and at most ``search.step_processes``: one process per thread, each on one
thread, since GNU OpenMP's thread pool does not survive a fork (a helper on two threads
hung at its first parallel product). A worker of ``--workers``, given one thread, never
splits; a process with more threads than ``search.step_processes`` steps alone on all of
them. The parent gets its threads back when the batch shrinks below two parts or the
search ends. A helper that dies is replaced by the parent stepping its rows itself, with a
warning.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import traceback
import warnings
from dataclasses import fields

import torch

from flexgrasp.search.problem import Candidates, GraspProblem

_FIELDS = [f.name for f in fields(Candidates)]

#: parts begin at multiples of this many rows. torch's reductions across the rows of a
#: (V, B) tensor (the obstacle term over its vertex-major distances) run 32 rows at a time,
#: then the rest: a part beginning elsewhere sums some rows in another order (measured: a
#: batch of 48 cut after 8, 16, 24 or 40 rows differs in the last bits, after 32 not)
ROW_ALIGN = 32


def _step_rows(
    problem: GraspProblem, c: Candidates, refine: int, full: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """Evaluate ``c`` and back-propagate its finite totals (into whatever ``c`` was computed
    from); -> (total (B,), term matrix (B, T)), detached."""
    ev = problem.evaluate(c, refine_iters=refine, full=full)
    finite = torch.isfinite(ev.total)
    ev.total[finite].sum().backward()
    return ev.total.detach(), ev.term_matrix.detach()


def _leaves(c: Candidates) -> Candidates:
    """``c``'s values as new leaves that take gradients where ``c``'s variables did."""
    return Candidates(
        **{n: getattr(c, n).detach().requires_grad_(getattr(c, n).requires_grad) for n in _FIELDS}
    )


def _serve(conn, problems: list[GraspProblem]) -> None:
    """A helper's loop: requests (problem index, rows, refine, full) -> ("ok", total, terms,
    gradients) or ("error", traceback), until the parent sends None or hangs up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    torch.set_num_threads(1)  # GNU OpenMP's pool does not survive the fork (StepSplit)
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            break
        if request is None:
            break
        index, rows, grads_wanted, refine, full = request
        try:
            c = Candidates(
                **{n: torch.from_numpy(rows[n]).requires_grad_(grads_wanted[n]) for n in _FIELDS}
            )
            total, terms = _step_rows(problems[index], c, refine, full)
            grads = {
                n: None if getattr(c, n).grad is None else getattr(c, n).grad.numpy()
                for n in _FIELDS
            }
            reply = ("ok", total.numpy(), terms.numpy(), grads)
        except Exception:  # noqa: BLE001 - the parent raises it with the helper's traceback
            reply = ("error", traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            break
    conn.close()


class _Helper:
    """One forked helper process and the parent's end of its pipe."""

    def __init__(self, problems: list[GraspProblem]) -> None:
        ctx = multiprocessing.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_serve, args=(child, problems), daemon=True, name="flexgrasp-step"
        )
        self.process.start()
        child.close()
        self.pending = 0  # requests sent and not yet answered

    def close(self) -> None:
        try:
            # a reply left unread (an error in this process mid-step) may fill the pipe and
            # hold the helper in its send: read it first
            while self.pending > 0 and self.conn.poll(5):
                self.conn.recv()
                self.pending -= 1
            self.conn.send(None)
        except (BrokenPipeError, EOFError, OSError):
            pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)
        self.conn.close()


def can_fork() -> bool:
    """Whether helpers can be forked here: Linux's ``fork``, not inside a daemonic process
    (multiprocessing forbids those children) nor a Ray worker (its core worker's threads do
    not survive a fork; Ray gives it its cores as threads)."""
    return (
        sys.platform.startswith("linux")
        and "fork" in multiprocessing.get_all_start_methods()
        and not multiprocessing.current_process().daemon
        and "RAY_RAYLET_PID" not in os.environ
    )


class StepSplit:
    """The steps of one search, each split over this process and forked helpers, one per
    torch thread where there are 2 to ``processes`` of them (else this process steps alone),
    a process taking at least ``min_rows`` candidates (module docstring).

    Use :meth:`step` for every step and :meth:`close` at the end."""

    def __init__(self, problems: list[GraspProblem], processes: int, min_rows: int) -> None:
        self.problems = problems
        self.min_rows = max(1, int(min_rows))
        self.threads = torch.get_num_threads()  # the parent's, restored by close()
        cpu = all(p.device.type == "cpu" for p in problems)
        # a thread per process: GNU OpenMP's pool does not survive a fork, and a helper on
        # two torch threads waited forever at its first parallel product's barrier. So a
        # process with more threads than ``processes`` keeps them all and steps alone
        split = cpu and can_fork() and 2 <= self.threads <= int(processes)
        self.processes = self.threads if split else 1
        self.helpers: list[_Helper] = []

    def bounds(self, rows: int) -> list[int]:
        """Where the parts of a batch of ``rows`` candidates begin and end: [0, ..., rows],
        as even as multiples of :data:`ROW_ALIGN` allow ([0, rows]: not split)."""
        parts = max(1, min(self.processes, rows // self.min_rows))
        inner = {round(k * rows / parts / ROW_ALIGN) * ROW_ALIGN for k in range(1, parts)}
        return [0, *sorted(b for b in inner if 0 < b < rows), rows]

    def parts(self, rows: int) -> int:
        """How many processes step a batch of ``rows`` candidates (1: this one alone)."""
        return len(self.bounds(rows)) - 1

    def step(
        self, index: int, c: Candidates, refine: int, full: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of problem ``index``'s candidates ``c`` (B, computed from the latents and
        the mapping MLP): their evaluation, with the finite totals back-propagated into what
        ``c`` was computed from. -> (total (B,), term matrix (B, T)), detached."""
        problem = self.problems[index]
        bounds = self.bounds(len(c))
        parts = len(bounds) - 1
        if parts == 1:
            return _step_rows(problem, c, refine, full)
        if len(self.helpers) < parts - 1:
            self._start(parts - 1)
        wanted = {n: getattr(c, n).requires_grad for n in _FIELDS}
        sent = []
        for helper, lo, hi in zip(self.helpers, bounds[1:-1], bounds[2:], strict=False):
            rows = {n: getattr(c, n)[lo:hi].detach().numpy() for n in _FIELDS}
            sent.append((helper, lo, hi, self._send(helper, (index, rows, wanted, refine, full))))
        own = _leaves(c.index(slice(0, bounds[1])))
        total, terms = _step_rows(problem, own, refine, full)
        totals, term_rows = [total], [terms]
        grads = {n: [getattr(own, n).grad] for n in _FIELDS}
        for helper, lo, hi, ok in sent:
            reply = self._receive(helper) if ok else None
            if reply is None:  # the helper is gone: its rows are stepped here
                rows = _leaves(c.index(slice(lo, hi)))
                total, terms = _step_rows(problem, rows, refine, full)
                part_grads = {n: getattr(rows, n).grad for n in _FIELDS}
            else:
                total, terms = torch.from_numpy(reply[1]), torch.from_numpy(reply[2])
                part_grads = {
                    n: None if g is None else torch.from_numpy(g) for n, g in reply[3].items()
                }
            totals.append(total)
            term_rows.append(terms)
            for n in _FIELDS:
                grads[n].append(part_grads[n])
        roots, root_grads = [], []
        for n in _FIELDS:
            parts_of = grads[n]
            if not wanted[n] or all(g is None for g in parts_of):
                continue
            value = getattr(c, n)
            bounds_of = zip(bounds[:-1], bounds[1:], strict=True)
            roots.append(value)
            root_grads.append(
                torch.cat(
                    [
                        value.new_zeros((hi - lo, *value.shape[1:])) if g is None else g
                        for g, (lo, hi) in zip(parts_of, bounds_of, strict=True)
                    ]
                )
            )
        if roots:
            torch.autograd.backward(roots, root_grads)
        if self.processes == 1:  # a helper was lost: the others are not asked again
            self.close()
        return torch.cat(totals), torch.cat(term_rows)

    def shrink_to(self, sizes: list[int]) -> None:
        """Stop the helpers once no batch of these ``sizes`` is split any more (batches
        only shrink in a search)."""
        if self.helpers and all(self.parts(n) == 1 for n in sizes):
            self.close()

    def _start(self, count: int) -> None:
        torch.set_num_threads(1)
        while len(self.helpers) < count:
            self.helpers.append(_Helper(self.problems))

    def _send(self, helper: _Helper, request) -> bool:
        try:
            helper.conn.send(request)
            helper.pending += 1
            return True
        except (BrokenPipeError, OSError):
            self._lost(helper)
            return False

    def _receive(self, helper: _Helper):
        try:
            reply = helper.conn.recv()
        except (EOFError, OSError):
            self._lost(helper)
            return None
        helper.pending -= 1
        if reply[0] == "error":
            raise RuntimeError(f"a search step's helper process failed:\n{reply[1]}")
        return reply

    def _lost(self, helper: _Helper) -> None:
        warnings.warn(
            f"the search's helper process {helper.process.pid} stopped "
            f"(exit code {helper.process.exitcode}); this process steps its candidates "
            "from now on",
            RuntimeWarning,
            stacklevel=3,
        )
        self.processes = 1  # no new helpers: the others finish the steps they have

    def close(self) -> None:
        """Stop the helpers and give this process its threads back."""
        for helper in self.helpers:
            helper.close()
        if self.helpers:
            torch.set_num_threads(self.threads)
        self.helpers = []


__all__ = ["StepSplit", "can_fork"]

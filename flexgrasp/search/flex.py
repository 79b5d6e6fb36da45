"""FLEX: full-body latent exploration (paper section 4 and supplement).

N latent vectors z go through one shared mapping MLP (z -> Linear -> ReLU -> Linear) to the
candidates' search variables; Adam optimizes z (lr 1e-3) and the MLP (lr 1e-4) while every
prior stays frozen. The worst half is dropped at the pruning iterations (500 -> 16 by
iteration 300); the survivors' latents keep being optimized (their Adam state moves with
them; the official code's defect, a new latent tensor the optimizer never sees, is not
reproduced). The learning rates drop by 5 at iteration 300.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from flexgrasp.config import Config
from flexgrasp.search.problem import LOSS_TERMS, Candidates, GraspProblem


class _ScaleGrad(torch.autograd.Function):
    """Identity forward; the gradient is multiplied by ``scale`` on the way back."""

    @staticmethod
    def forward(ctx, x, scale: float):
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad):
        return grad * ctx.scale, None


def scale_grad(x: torch.Tensor, scale: float) -> torch.Tensor:
    return x if scale == 1.0 else _ScaleGrad.apply(x, scale)


class MappingNet(nn.Module):
    """z (B, z_dim) -> named outputs (B, size) * scale, with per-output gradient scales.

    heads: name -> (size, output scale, gradient scale, initial gain). The gain shrinks the
    last layer's initial weights of that output: translation and yaw start at their explicit
    initial values instead of metres of random offset (x10 scaling of a default-initialized
    layer), while pose latents and approach angles start spread by the random MLP.
    """

    def __init__(self, z_dim: int, hidden: int, heads: dict[str, tuple[int, float, float, float]]):
        super().__init__()
        self.heads = dict(heads)
        self.fc1 = nn.Linear(z_dim, hidden)
        self.fc2 = nn.Linear(hidden, sum(size for size, *_ in self.heads.values()))
        with torch.no_grad():
            start = 0
            for size, _, _, gain in self.heads.values():
                self.fc2.weight[start : start + size] *= gain
                self.fc2.bias[start : start + size] *= gain
                start += size

    def forward(self, z: torch.Tensor) -> dict[str, torch.Tensor]:
        raw = self.fc2(torch.relu(self.fc1(z)))
        out, start = {}, 0
        for name, (size, scale, grad_scale, _) in self.heads.items():
            out[name] = scale_grad(raw[:, start : start + size], grad_scale) * scale
            start += size
        return out


@dataclass
class InitialState:
    """Explicit starting values added to the MLP's outputs: pelvis xy (B, 2) on free floor
    around the object, yaw (B,) facing it within the spread."""

    transl_xy: torch.Tensor
    yaw: torch.Tensor

    def index(self, idx) -> InitialState:
        return InitialState(self.transl_xy[idx], self.yaw[idx])


def initial_state(problem: GraspProblem, count: int, generator: torch.Generator) -> InitialState:
    """Pelvis positions at U(min, min + radius) from the object, preferring floor where a
    standing body's column (0.12 m radius, up to 1.5 m) is clear of obstacles."""
    s = problem.cfg.search
    center = problem.object_center
    pool = 4 * count
    r = s.init_min_distance_m + s.init_transl_radius_m * torch.rand(pool, generator=generator)
    phi = 2 * math.pi * torch.rand(pool, generator=generator)
    xy = center[:2] + torch.stack([r * torch.cos(phi), r * torch.sin(phi)], 1)
    heights = torch.tensor([0.1, 0.4, 0.7, 1.0, 1.3, 1.5])
    column = torch.cat([xy[:, None].expand(-1, len(heights), -1),
                        heights[None, :, None].expand(pool, -1, 1)], -1)  # fmt: skip
    with torch.no_grad():
        clearance = problem.obstacle_sd(column.to(problem.device)).amin(1).cpu()
    free = clearance > 0.12
    # free positions first (in draw order), then the clearest of the rest
    rest = torch.argsort(-clearance.masked_fill(free, -1e9))[: pool - int(free.sum())]
    order = torch.cat([torch.nonzero(free).squeeze(1), rest])
    xy = xy[order[:count]]
    d = center[:2] - xy
    facing = torch.atan2(d[:, 0], -d[:, 1])  # the body faces -y at yaw 0
    spread = s.init_yaw_spread_rad * (2 * torch.rand(count, generator=generator) - 1)
    return InitialState(xy.to(problem.device), (facing + spread).to(problem.device))


def mapping_heads(problem: GraspProblem, cfg: Config) -> dict[str, tuple[int, float, float, float]]:
    s = cfg.search
    gain = s.init_head_gain
    return {
        "pose_latent": (problem.pose_dim, s.scale_pose_latent, s.grad_scale_pose_latent, 1.0),
        "grasp_latent": (problem.grasp_dim, s.scale_grasp_latent, 1.0, 1.0),
        "alpha": (3, s.scale_angle, 1.0, 1.0),
        "transl_xy": (2, s.scale_transl, s.grad_scale_transl, gain),
        "yaw": (1, s.scale_angle, 1.0, gain),
        "pitch_roll": (2, s.scale_angle, 1.0, gain),
    }


def candidates_from(out: dict[str, torch.Tensor], init: InitialState) -> Candidates:
    return Candidates(
        pose_latent=out["pose_latent"],
        grasp_latent=out["grasp_latent"],
        alpha=out["alpha"],
        transl_xy=init.transl_xy + out["transl_xy"],
        yaw=init.yaw + out["yaw"][:, 0],
        pitch_roll=out["pitch_roll"],
    )


def loss_weights(cfg: Config) -> dict[str, float]:
    s = cfg.search
    w_obst = 0.0 if s.ablation == "no_obstacle" else s.w_obstacle
    return {"hand_match": s.w_hand_match, "obstacle_inter": w_obst, "obstacle_conn": w_obst,
            "gaze": s.w_gaze}  # fmt: skip


def freeze_ablated(c: Candidates, start: Candidates, ablation: str) -> Candidates:
    """Replace the variables an ablation freezes by their starting values."""
    if ablation == "no_grasp_opt":
        c.alpha, c.grasp_latent = start.alpha, start.grasp_latent
    elif ablation == "no_pose_opt":
        c.pose_latent = start.pose_latent
    return c


@dataclass
class SearchOutcome:
    """The kept candidates (K) sorted by loss, and how the search went."""

    candidates: Candidates
    losses: torch.Tensor  # (K,)
    history: list[dict] = field(default_factory=list)  # per iteration: best/median/survivors
    interrupted: bool = False
    iterations: int = 0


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


Progress = Callable[[dict], None]


def report(history: list[dict], progress: Progress | None, it: int, losses: torch.Tensor,
           terms: dict[str, torch.Tensor] | None = None) -> None:  # fmt: skip
    """Append a progress row (iteration, survivors, best and median loss, term means)."""
    row = {"iter": it, "survivors": len(losses), "best": float(losses.min()),
           "median": float(losses.median())}  # fmt: skip
    for k, v in (terms or {}).items():
        row[k] = float(v)
    history.append(row)
    if progress is not None:
        progress(row)


def flex_search(problem: GraspProblem, progress: Progress | None = None) -> SearchOutcome:
    """Run FLEX on ``problem`` with its configuration; returns the best ``keep`` candidates.

    Ctrl-C stops the iterations; the candidates reached so far are returned (interrupted)."""
    cfg = problem.cfg
    s, dev = cfg.search, problem.device
    gen = torch.Generator().manual_seed(s.seed)
    z = torch.randn(s.latents, s.z_dim, generator=gen)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(s.seed)
        net = MappingNet(s.z_dim, s.hidden, mapping_heads(problem, cfg)).to(dev)
    init = initial_state(problem, s.latents, gen)
    z = nn.Parameter(z.to(dev))
    opt = torch.optim.Adam([{"params": [z], "lr": s.lr_z},
                            {"params": list(net.parameters()), "lr": s.lr_mlp}])  # fmt: skip
    with torch.no_grad():
        start = candidates_from(net(z), init).detach()
    weights = loss_weights(cfg)
    use_pgp = s.ablation != "no_pose_ground"
    prune = sorted(set(s.prune_iters))
    last = torch.zeros(s.latents, device=dev)
    history: list[dict] = []
    interrupted, it = False, 0
    try:
        for it in range(s.iters):
            if it == s.lr_drop_iter:
                for group in opt.param_groups:
                    group["lr"] /= s.lr_drop_factor
            if it in prune and len(last) > s.keep:
                n_keep = max(s.keep, math.ceil(len(last) / 2))
                idx = torch.sort(torch.argsort(last)[:n_keep]).values
                z = _shrink_param(opt, z, idx)
                init, start, last = init.index(idx), start.index(idx), last[idx]
            refine = s.grasp_refine_iters if it >= s.grasp_refine_from_iter else 0
            cand = freeze_ablated(candidates_from(net(z), init), start, s.ablation)
            ev = problem.evaluate(cand, refine_iters=refine, weights=weights,
                                  use_ground_prior=use_pgp)  # fmt: skip
            finite = torch.isfinite(ev.total)
            opt.zero_grad(set_to_none=True)
            ev.total[finite].sum().backward()
            for group in opt.param_groups:
                for p in group["params"]:
                    if p.grad is not None:
                        p.grad.nan_to_num_(0.0, 0.0, 0.0)
            opt.step()
            last = torch.where(finite, ev.total.detach(), torch.full_like(ev.total, math.inf))
            means = {k: ev.terms[k].detach()[finite].mean() if finite.any() else math.nan
                     for k in LOSS_TERMS}  # fmt: skip
            report(history, progress, it, last, means)
    except KeyboardInterrupt:
        interrupted = True
    # the candidates as they are now (after the last step), best first
    with torch.no_grad():
        cand = freeze_ablated(candidates_from(net(z), init), start, s.ablation)
        ev = problem.evaluate(cand, refine_iters=s.grasp_refine_iters, weights=weights,
                              use_ground_prior=use_pgp)  # fmt: skip
    total = torch.where(torch.isfinite(ev.total), ev.total, torch.full_like(ev.total, math.inf))
    order = torch.argsort(total)[: s.keep]
    return SearchOutcome(cand.index(order), total[order], history, interrupted,
                         iterations=it + 1 if history else 0)  # fmt: skip


__all__ = ["MappingNet", "SearchOutcome", "flex_search", "initial_state"]

"""Where every search method starts: FLEX's mapping MLP from latents z to the candidate
variables, and the explicit starting positions and headings it adds to.

N latent vectors z go through one shared MLP (z -> Linear -> ReLU -> Linear) to (v, w,
alpha, t_xy, yaw, pitch/roll), each output scaled (paper supplement: v x5, translation x10,
angles x20) and its gradient scaled on the way back (t_xy / 3, v x10). The ranking and
CMA-ES baselines draw their candidates from the same distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from flexgrasp.search.problem import Candidates, GraspProblem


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
    """x unchanged; its gradient multiplied by ``scale``."""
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


def mapping_heads(problem: GraspProblem) -> dict[str, tuple[int, float, float, float]]:
    """The mapping MLP's outputs for ``problem``: (size, scale, gradient scale, gain)."""
    s = problem.cfg.search
    gain = s.init_head_gain
    return {
        "pose_latent": (problem.pose_dim, s.scale_pose_latent, s.grad_scale_pose_latent, 1.0),
        # one grasp latent per grasping hand
        "grasp_latent": (problem.grasp_dim * problem.hands, s.scale_grasp_latent, 1.0, 1.0),
        "alpha": (3, s.scale_angle, 1.0, 1.0),
        "transl_xy": (2, s.scale_transl, s.grad_scale_transl, gain),
        "yaw": (1, s.scale_angle, 1.0, gain),
        "pitch_roll": (2, s.scale_angle, 1.0, gain),
        # two hands: the left approach's rotation away from the right's mirror image
        # (GraspProblem.left_approach); it starts at the mirror image, as yaw at its start
        **({"alpha_left": (3, s.scale_angle, 1.0, gain)} if problem.two_handed else {}),
    }


def seeded_mapping_net(problem: GraspProblem) -> MappingNet:
    """The mapping MLP initialized from ``search.seed`` alone (the global RNG is restored
    afterwards, so earlier or later draws do not change it)."""
    s = problem.cfg.search
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(s.seed)
        net = MappingNet(s.z_dim, s.hidden, mapping_heads(problem))
    return net.to(problem.device)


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
    standing body's column (0.12 m radius, up to 1.5 m) is clear of obstacles; for two hands,
    also where the object is in clear reach (:func:`clear_reach`), facing it within the
    narrower ``search.two_hand_yaw_spread_rad``."""
    s = problem.cfg.search
    center = problem.object_center
    pool = 4 * count
    r = s.init_min_distance_m + s.init_transl_radius_m * torch.rand(pool, generator=generator)
    phi = 2 * math.pi * torch.rand(pool, generator=generator)
    xy = center[:2] + torch.stack([r * torch.cos(phi), r * torch.sin(phi)], 1)
    heights = torch.tensor([0.1, 0.4, 0.7, 1.0, 1.3, 1.5])
    column = torch.cat(
        [xy[:, None].expand(-1, len(heights), -1), heights[None, :, None].expand(pool, -1, 1)],
        -1,
    )
    with torch.no_grad():
        clearance = problem.obstacle_sd(column.to(problem.device)).amin(1).cpu()
    free = clearance > 0.12
    spread_rad = s.init_yaw_spread_rad
    if problem.two_handed and s.two_hand_clear_reach:
        reach = clear_reach(problem, xy)
        if bool((free & reach).any()):  # else (the object shut in) the free floor as before
            # free and in reach first; the rest ranked below them by clearance
            clearance = clearance + 10.0 * reach
            free = free & reach
        spread_rad = s.two_hand_yaw_spread_rad
    # free positions first (in draw order), then the clearest of the rest
    rest = torch.argsort(-clearance.masked_fill(free, -1e9))[: pool - int(free.sum())]
    order = torch.cat([torch.nonzero(free).squeeze(1), rest])
    xy = xy[order[:count]]
    d = center[:2] - xy
    facing = torch.atan2(d[:, 0], -d[:, 1])  # the body faces -y at yaw 0
    spread = spread_rad * (2 * torch.rand(count, generator=generator) - 1)
    return InitialState(xy.to(problem.device), (facing + spread).to(problem.device))


#: how far (m) from the object's centre the reach line starts: its own extent (and the
#: support right under it) is not in the way of the arms
_REACH_FROM_M = 0.25


def clear_reach(problem: GraspProblem, xy: torch.Tensor, samples: int = 24) -> torch.Tensor:
    """Whether the object is in clear reach from pelvis positions ``xy`` (P, 2) m: the
    straight line at the object's height from ``_REACH_FROM_M`` off its centre to above the
    position is outside the (thickened) obstacles. -> (P,) bool. A body there can put both
    arms in along that line, as people reach into a fridge or a cupboard from its front;
    one beside the furniture has a wall between its arms and the object."""
    center = problem.object_center
    toward = torch.nn.functional.normalize(xy - center[:2], dim=1)  # (P, 2) to the body
    dist = (xy - center[:2]).norm(dim=1, keepdim=True)
    t = torch.linspace(0.0, 1.0, samples)[None, :]  # (1, S)
    along = _REACH_FROM_M + t * (dist - _REACH_FROM_M).clamp(min=0.0)  # (P, S) m
    line = center[None, None, :2] + along[..., None] * toward[:, None]
    points = torch.cat([line, center[2].expand(*line.shape[:2], 1)], -1)
    with torch.no_grad():
        return problem.obstacle_sd(points.to(problem.device)).amin(1).cpu() > 0.0


def candidates_from(out: dict[str, torch.Tensor], init: InitialState) -> Candidates:
    """The mapping MLP's outputs plus the starting state, as candidate variables."""
    alpha = out["alpha"]
    if "alpha_left" in out:  # two hands: (B, 6), the right's approach then the left's residual
        alpha = torch.cat([alpha, out["alpha_left"]], 1)
    return Candidates(
        pose_latent=out["pose_latent"],
        grasp_latent=out["grasp_latent"],
        alpha=alpha,
        transl_xy=init.transl_xy + out["transl_xy"],
        yaw=init.yaw + out["yaw"][:, 0],
        pitch_roll=out["pitch_roll"],
    )


__all__ = [
    "InitialState",
    "MappingNet",
    "candidates_from",
    "clear_reach",
    "initial_state",
    "mapping_heads",
    "seeded_mapping_net",
]

"""The FLEX loss terms (paper section 4.3), each per candidate human: shape (B,).

All distances in metres, angles in radians; ``sd`` is a signed distance to the (thickened)
obstacles, negative inside.
"""

from __future__ import annotations

import numpy as np
import torch

from flexgrasp.geometry.graph import batched_components


def hand_match_loss(
    body_hand: torch.Tensor, grasp_hand: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """Weighted mean L2 distance between corresponding hand vertices.

    body_hand, grasp_hand: (B, H, 3); weights: (H,) (the wrist region weighs 3, the rest 1).
    """
    dist = (body_hand - grasp_hand).norm(dim=-1)
    return (dist * weights).sum(1) / weights.sum()


def obstacle_intersection_loss(sd: torch.Tensor) -> torch.Tensor:
    """Mean over body vertices of |min(0, sd)|: sd (B, V) -> (B,)."""
    return torch.relu(-sd).mean(1)


def obstacle_connectivity_loss(
    sd: torch.Tensor, edges: np.ndarray, num_vertices: int | None = None
) -> torch.Tensor:
    """Penalty on body parts that passed *through* an obstacle.

    sd: (B, S) signed distances of the subsampled body graph's vertices; edges: (E, 2) its
    edges. Vertices inside (sd < 0) are removed; the outside vertices that are not in the
    largest remaining component are penalized by their distance to the obstacle, summed and
    divided by ``num_vertices`` (default S). -> (B,)
    """
    keep = (sd.detach() >= 0).cpu().numpy()
    discon = np.zeros_like(keep)
    # a body with no vertex inside is one component: only the others need the graph search
    cut = np.flatnonzero(~keep.all(1))
    if len(cut):
        _, in_largest = batched_components(edges, keep[cut])
        discon[cut] = keep[cut] & ~in_largest
    n = sd.shape[1] if num_vertices is None else num_vertices
    return (sd * torch.as_tensor(discon, device=sd.device)).sum(1) / n


def gaze_loss(head_back: torch.Tensor, head_front: torch.Tensor, target: torch.Tensor):
    """Angle (radians) between the head's back->front vector and back->target.

    head_back, head_front: (B, 3); target: (3,) or (B, 3). -> (B,)
    """
    a = torch.nn.functional.normalize(head_front - head_back, dim=-1)
    b = torch.nn.functional.normalize(target - head_back, dim=-1)
    # clamped short of +-1: acos has an infinite slope there
    return torch.arccos((a * b).sum(-1).clamp(-1 + 1e-6, 1 - 1e-6))

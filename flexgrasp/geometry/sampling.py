"""Deterministic point sets."""

from __future__ import annotations

import numpy as np
import torch


def fibonacci_sphere(count: int) -> torch.Tensor:
    """(count, 3) unit vectors spread evenly over the sphere."""
    i = torch.arange(count, dtype=torch.float64) + 0.5
    z = 1 - 2 * i / count
    phi = np.pi * (1 + 5**0.5) * i
    r = torch.sqrt(1 - z**2)
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi), z], -1).float()

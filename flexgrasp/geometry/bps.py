"""Basis point set (BPS) encoding of objects, as GrabNet uses it.

The feature of each basis point is its distance (metres) to the nearest object point.
GrabNet's ``bps.npz`` holds ``basis`` (4096, 3) float64 inside a 0.15 m ball.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from flexgrasp.errors import ModelFileError

GRABNET_BPS_POINTS = 4096
GRABNET_BPS_RADIUS_M = 0.15


def make_bps_basis(
    count: int = GRABNET_BPS_POINTS, radius_m: float = GRABNET_BPS_RADIUS_M, seed: int = 0
) -> np.ndarray:
    """(count, 3) float64 points uniform in a ball of ``radius_m``, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    r = radius_m * rng.uniform(size=(count, 1)) ** (1.0 / 3.0)
    return direction * r


def save_bps_basis(path: str | Path, basis: np.ndarray) -> None:
    np.savez(path, basis=np.asarray(basis, dtype=np.float64))


def load_bps_basis(path: str | Path) -> np.ndarray:
    """Read a GrabNet-format ``bps.npz``; returns (N, 3) float64."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: BPS file not found (GrabNet ships it as bps.npz)")
    try:
        with np.load(path) as data:
            if "basis" not in data:
                raise ModelFileError(f"{path}: no 'basis' array (keys: {list(data.keys())})")
            basis = np.asarray(data["basis"], dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a readable .npz file ({exc})") from exc
    if basis.ndim != 2 or basis.shape[1] != 3 or not np.isfinite(basis).all():
        raise ModelFileError(f"{path}: 'basis' must be finite (N, 3), got shape {basis.shape}")
    return basis


def bps_encode(points: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Exact encoding: points (N, 3) or (B, N, 3) -> distances (n_basis,) or (B, n_basis)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 2:
        return cKDTree(pts).query(basis)[0]
    return np.stack([cKDTree(p).query(basis)[0] for p in pts])


def bps_encode_torch(points: torch.Tensor, basis: torch.Tensor, chunk: int = 1024) -> torch.Tensor:
    """Differentiable encoding w.r.t. both arguments: points (B, N, 3), basis (B or 1, K, 3)
    -> (B, K) distances, computed in chunks of basis points to bound memory."""
    if basis.dim() == 2:
        basis = basis[None]
    out = []
    for start in range(0, basis.shape[1], chunk):
        d = torch.cdist(basis[:, start : start + chunk].expand(points.shape[0], -1, -1), points)
        out.append(d.min(dim=-1).values)
    return torch.cat(out, dim=1)

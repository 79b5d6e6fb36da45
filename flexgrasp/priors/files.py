"""Reading prior weight files with errors a user can act on."""

from __future__ import annotations

from pathlib import Path

import torch

from flexgrasp.errors import ModelFileError


def load_torch_file(path: str | Path):
    """``torch.load`` on the CPU; a missing or unreadable file raises :class:`ModelFileError`."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # corrupt or not a torch file
        raise ModelFileError(f"cannot read {path} as a PyTorch file: {exc}") from exc

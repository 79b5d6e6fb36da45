"""torch's OpenMP threads and the search's kernels on few cores.

torch's OpenMP threads spin ~300,000 times after each parallel region before they sleep; on
few cores they then compete with the Warp kernels' threads, which the search runs between
torch's operations: the obstacle distances of 500 candidates took 21 against 13.5 ms, a step
0-25 % longer (docs/method.md, "Performance"). libgomp reads ``GOMP_SPINCOUNT`` once, when
torch loads it, so ``import flexgrasp`` sets it before torch is imported; where torch came
first it is too late, and :func:`warn_if_spinning` says so.
"""

from __future__ import annotations

import os
import sys
import warnings

#: torch was imported before flexgrasp, the spin count unset: too late to set it
SPIN_SET_TOO_LATE = "torch" in sys.modules and "GOMP_SPINCOUNT" not in os.environ
os.environ.setdefault("GOMP_SPINCOUNT", "10000")


def warn_if_spinning(threads: int) -> None:
    """Warn (once per call site) where torch's ``threads`` OpenMP threads keep the default
    spin count: torch was imported before flexgrasp."""
    if SPIN_SET_TOO_LATE and threads > 1:
        warnings.warn(
            "torch was imported before flexgrasp, so its OpenMP threads spin after each "
            "operation and slow the search's Warp kernels down (the obstacle distances 1.6x on "
            "2 cores): import flexgrasp first, or set GOMP_SPINCOUNT=10000 before starting "
            "Python",
            stacklevel=3,
        )


__all__ = ["SPIN_SET_TOO_LATE", "warn_if_spinning"]

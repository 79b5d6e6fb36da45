"""Timing helper shared by the benchmark scripts."""

from __future__ import annotations

import statistics
import time

REPEATS = 7


def median_ms(fn) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``REPEATS`` runs, after a warm-up."""
    fn()
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)

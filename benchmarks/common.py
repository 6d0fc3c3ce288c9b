"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_ms(fn: Callable[[int], object], n: int) -> float:
    """Median wall time of ``fn(k)`` for k = 0..n-1 in milliseconds, after one warm-up call."""
    fn(0)
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))

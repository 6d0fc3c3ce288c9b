"""Timing and loopback helpers shared by the benchmarks (and the tests that start servers)."""

from __future__ import annotations

import socket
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


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_port(port: int, timeout_s: float = 60.0) -> None:
    """Return once something accepts connections on 127.0.0.1:``port``; TimeoutError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"nothing listens on port {port} after {timeout_s} s")

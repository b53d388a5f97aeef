"""A fixed pure-Python workload timed beside each benchmark: the machines here
change speed by tens of percent from one minute to the next (shared hosts), so
each table says how fast the machine was while it was measured."""
from __future__ import annotations

import time


def reference_seconds(repeats: int = 3) -> float:
    """Best of ``repeats`` timings of 10^7 integer additions in a Python loop."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        total = 0
        for i in range(10_000_000):
            total += i
        best = min(best, time.perf_counter() - t0)
    return best

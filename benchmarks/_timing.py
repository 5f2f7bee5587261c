"""Timing helper shared by the benchmarks (run them as ``python benchmarks/NAME.py``)."""

import time


def best_of(fn, repeat):
    """``(best wall time over repeat calls, the last result)``."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out

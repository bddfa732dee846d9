"""The one timing helper: interleaved runs, medians, and ratios taken run by run.

On a shared, noisy machine two things compared are timed in alternation (a, b, a, b, ...)
so that a slow spell hits both, and a ratio is the median of the per-run ratios.
"""
from __future__ import annotations

import gc
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass
class Timing:
    """Seconds of each run of one function, and its last result."""
    times: list[float] = field(default_factory=list)
    result: Any = None

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def ms(self) -> float:
        return 1e3 * self.median

    def rate(self, n: float) -> float:
        """Items per second for ``n`` items per run (median run)."""
        return n / self.median


def measure(fns: dict[str, Callable[[], Any]], runs: int = 3, warmup: int = 1) -> dict[str, Timing]:
    """Time each function ``runs`` times, round-robin, after ``warmup`` untimed rounds."""
    out = {name: Timing() for name in fns}
    for _ in range(warmup):
        for name, fn in fns.items():
            out[name].result = fn()
    for _ in range(runs):
        for name, fn in fns.items():
            gc.collect()
            t0 = time.perf_counter()
            out[name].result = fn()
            out[name].times.append(time.perf_counter() - t0)
    return out


def time_once(fn: Callable[[], Any], runs: int = 3, warmup: int = 1) -> Timing:
    """:func:`measure` for a single function."""
    return measure({"fn": fn}, runs, warmup)["fn"]


def ratio(a: Timing, b: Timing) -> float:
    """Median over runs of ``time(a) / time(b)`` (runs were interleaved by :func:`measure`)."""
    return statistics.median(x / y for x, y in zip(a.times, b.times))

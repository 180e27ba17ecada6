"""What the benchmarks share: per-call cost in microseconds, and running one with its report."""
from __future__ import annotations

import statistics
import time


def per_call_us(fn, reps: int) -> float:
    """Wall time of ``fn(reps)`` per repetition [us] (fn runs its own loop of reps)."""
    t0 = time.perf_counter()
    fn(reps)
    return (time.perf_counter() - t0) / reps * 1e6


def median_us(fn, reps: int, rounds: int) -> float:
    """Median over ``rounds`` of per_call_us(fn, reps)."""
    return float(statistics.median(per_call_us(fn, reps) for _ in range(rounds)))


def report(args, bench, show) -> dict:
    """Run ``bench(quick=args.quick)``; print it with ``show`` unless args.json; return the figures."""
    res = bench(quick=bool(getattr(args, "quick", False)))
    if not getattr(args, "json", False):
        show(res)
    return res

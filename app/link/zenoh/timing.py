"""Keeping a wall-clock period: sleep most of the wait, spin the rest.

``time.sleep`` on Linux wakes 50-100 us late (more on a busy machine); a pure spin burns a
core. ``sleep_until`` sleeps until SPIN_S before the deadline, then spins (yielding the GIL
with ``sleep(0)``) for the last part. It allocates nothing per call, so a real-time loop
built on it stays free of garbage-collector pauses.
"""
from __future__ import annotations

import time

import numpy as np

SPIN_S = 3e-4       # spin the last 0.3 ms
_SLEEP_MARGIN = 2e-4  # a sleep of d returns up to this much late on a quiet machine

_now = time.perf_counter
_sleep = time.sleep


def sleep_until(target: float) -> None:
    """Return as soon as possible after ``time.perf_counter() >= target``."""
    rem = target - _now()
    if rem > SPIN_S + _SLEEP_MARGIN:
        _sleep(rem - SPIN_S - _SLEEP_MARGIN)
    while _now() < target:
        _sleep(0)


def bare_timer(seconds: float, period: float = 1e-3, out=None):
    """Baseline: tick at ``period`` for ``seconds`` doing nothing else; per-tick lateness [s].

    The same ``sleep_until`` a real-time loop uses, and the same re-anchoring rule: a tick
    later than a whole period moves the schedule (counted as missed periods). Returns
    (late array, missed periods).
    """
    n = max(1, int(round(seconds / period)))
    late = out if out is not None and len(out) >= n else [0.0] * n
    missed = 0
    t0 = _now()
    for k in range(n):
        target = t0 + (k + 1) * period
        sleep_until(target)
        d = _now() - target
        late[k] = d
        if d > period:
            missed += int(d / period)
            t0 = _now() - (k + 1) * period
    return late, missed


class LatencyRing:
    """The last ``size`` latencies [s] in a preallocated ring; percentiles in ms."""

    def __init__(self, size: int = 1 << 17):
        self.buf = np.zeros(size)
        self.n = 0

    def add(self, s: float) -> None:
        self.buf[self.n % len(self.buf)] = s
        self.n += 1

    def values(self):
        return self.buf[:min(self.n, len(self.buf))]

    def ms(self, q) -> list:
        v = self.values()
        return (np.percentile(v, q) * 1e3).tolist() if len(v) else [float("nan")] * len(q)

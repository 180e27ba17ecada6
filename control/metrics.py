"""Performance metrics P1-P4 of section IX, plus the RMS distance to the path."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Metrics:
    """P1: RMS h over the window; P2: settling time of |h| within |h(0)|/3; P3: peak joint
    torque over the whole run (t = 0 included); P4: RMS of ||u|| over the window;
    rms_dist: RMS Euclidean distance to the path over the window [m]."""

    P1: float
    P2: float
    P3: float
    P4: float
    rms_dist: float
    window_s: tuple[float, float]

    def as_dict(self):
        d = asdict(self)
        d["window_s"] = list(self.window_s)
        return d


def settling_time(t, h):
    """P2: the last time |h| leaves the band |h(0)|/3, interpolated between samples."""
    t = np.asarray(t, float)
    a = np.abs(np.asarray(h, float))
    thr = a[0] / 3.0
    out = np.nonzero(a > thr)[0]
    if len(out) == 0:
        return 0.0
    k = int(out[-1])
    if k + 1 >= len(a):
        return math.inf  # never settled within the run
    # a[k] > thr >= a[k + 1]
    f = (a[k] - thr) / (a[k] - a[k + 1])
    return float(t[k] + f * (t[k + 1] - t[k]))


def compute_metrics(t, h, u_norm, u_absmax, dist, window_start=None):
    """P1-P4 and rms_dist; the window is [window_start, t_end] (default: second half)."""
    t = np.asarray(t, float)
    t_end = float(t[-1]) if len(t) else 0.0
    if window_start is None or window_start >= t_end:
        window_start = 0.5 * t_end
    w = t >= window_start
    if not np.any(w):
        w = np.ones_like(t, bool)

    def rms(v):
        v = np.asarray(v, float)[w]
        return float(np.sqrt(np.mean(v * v)))

    return Metrics(P1=rms(h), P2=settling_time(t, h), P3=float(np.max(u_absmax)), P4=rms(u_norm),
                   rms_dist=rms(dist), window_s=(float(window_start), t_end))

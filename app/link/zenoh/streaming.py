"""P1-P4 accumulated chunk by chunk in bounded memory (stand-in until control.metrics has StreamingMetrics).

Same definitions as control.metrics.compute_metrics with the window [window_start, end]:
P1 RMS h and P4 RMS ||u|| over the window, P2 the last exit of |h| from |h(0)|/3
(interpolated; inf while outside), P3 the peak joint torque of the whole run.
"""
from __future__ import annotations

import math

import numpy as np


class StreamingMetrics:
    """add_chunk(t, h, u_norm, u_absmax, dist) per chunk of periods; values() at any time."""

    def __init__(self, window_start: float):
        self.ws = float(window_start)
        self.thr = None
        self.n = 0
        self.sh = self.su = self.sd = 0.0
        self.p3 = 0.0
        self.p2 = 0.0
        self.out = None  # (t, |h|) of the last sample outside the band, waiting for the next sample

    def add_chunk(self, t, h, u_norm, u_absmax, dist):
        t, a = np.asarray(t, float), np.abs(np.asarray(h, float))
        if not len(t):
            return
        if self.thr is None:
            self.thr = a[0] / 3.0
        if self.out is not None:  # the previous chunk ended outside the band
            self.p2 = self._cross(self.out, (t[0], a[0])) if a[0] <= self.thr else self.p2
            self.out = None if a[0] <= self.thr else self.out
        idx = np.nonzero(a > self.thr)[0]
        if len(idx):
            k = int(idx[-1])
            if k + 1 < len(a):
                self.p2, self.out = self._cross((t[k], a[k]), (t[k + 1], a[k + 1])), None
            else:
                self.out, self.p2 = (t[k], a[k]), math.inf
        self.p3 = max(self.p3, float(np.max(u_absmax)))
        w = t >= self.ws
        self.n += int(w.sum())
        self.sh += float(np.sum(np.square(np.asarray(h, float)[w])))
        self.su += float(np.sum(np.square(np.asarray(u_norm, float)[w])))
        self.sd += float(np.sum(np.square(np.asarray(dist, float)[w])))

    def _cross(self, p, q):
        (tk, ak), (tn, an) = p, q
        return float(tk + (ak - self.thr) / (ak - an) * (tn - tk))

    def values(self) -> dict:
        rms = (lambda s: math.sqrt(s / self.n)) if self.n else (lambda s: math.nan)
        return dict(P1=rms(self.sh), P2=self.p2 if self.thr is not None else math.nan, P3=self.p3,
                    P4=rms(self.su), rms_dist=rms(self.sd))

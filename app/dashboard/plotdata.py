"""What the plots draw: the chosen window of the robot-time history, min/max per pixel.

Everything here is in ROBOT time (the rows' own t), never in the page's wall time.
"""
from __future__ import annotations

import math

import numpy as np

from snakevhc.app.runtime.fields import HIST

T = HIST["t"]  # the robot-time column of history rows

NICE = (1.0, 2.0, 5.0)


def nice_ceil(x: float) -> float:
    """The smallest 1-2-5 x 10^k >= x (x > 0), so a whole-run axis grows in few steps."""
    if not x > 0 or not math.isfinite(x):
        return 1.0
    e = math.floor(math.log10(x))
    for m in NICE + (10.0,):
        v = m * 10.0 ** e
        if v >= x * (1 - 1e-12):
            return v
    return 10.0 ** (e + 1)


def window(H: np.ndarray, seconds: float):
    """(rows, x, (x_lo, x_hi)) of history H (column T = robot t) for a window of the last
    `seconds` (x = t - t_newest over [-seconds, 0]), or the whole run (x = t over [0, nice])."""
    if math.isfinite(seconds):
        if len(H) == 0:
            return H, np.zeros(0), (-seconds, 0.0)
        t_now = H[-1, T]
        k = int(np.searchsorted(H[:, T], t_now - seconds))
        H = H[k:]
        return H, H[:, T] - t_now, (-float(seconds), 0.0)
    if len(H) == 0:
        return H, np.zeros(0), (0.0, 1.0)
    lo = float(min(0.0, H[0, T]))
    return H, H[:, T].copy(), (lo, lo + nice_ceil(float(H[-1, T]) - lo))


def envelope(x: np.ndarray, ys, lo: float, hi: float, bins: int):
    """Min/max decimation: at most 2 points per bin of [lo, hi] in x for every series of ys.

    Each bin keeps its first and last x and, for each series, its minimum and maximum in
    the order the series visited them (rising bin: min then max), so peaks survive.
    Returns (x', [y'...]); inputs with at most 2*bins points are returned unchanged.
    """
    x = np.asarray(x, float)
    ys = [np.asarray(y, float) for y in ys]
    n = len(x)
    if n <= 2 * bins or not hi > lo:
        return x, ys
    b = np.clip(((x - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    ends = np.r_[starts[1:], n] - 1
    xo = np.empty(2 * len(starts))
    xo[0::2], xo[1::2] = x[starts], x[ends]
    out = []
    with np.errstate(invalid="ignore"):
        for y in ys:
            mn = np.fmin.reduceat(y, starts)
            mx = np.fmax.reduceat(y, starts)
            rising = ~(y[ends] < y[starts])
            yo = np.empty(2 * len(starts))
            yo[0::2] = np.where(rising, mn, mx)
            yo[1::2] = np.where(rising, mx, mn)
            out.append(yo)
    return xo, out

"""Fit a smooth curve through points (scipy splines) and pack it for the compiled kernel."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly, splprep

from snakevhc.control.paths.spline_kernel import HDR
from snakevhc.control.paths.validation import PathError

SEG_MAX_LEN = 0.25        # [m] pieces are cut to at most this length ...
SEG_MAX_TURN = math.pi / 6  # ... and at most this much turning, so each is nearly straight
SAMPLES = 16              # samples per segment for bounds, curvature and crossings


@dataclass(frozen=True)
class Fit:
    """A fitted curve: cubic segments (M, 8), kernel data, dense samples and their curvature."""

    coef: np.ndarray
    data: np.ndarray
    samples: np.ndarray      # (M * SAMPLES + 1, 2) in the direction of travel
    arclen: np.ndarray       # arc length at each sample
    kappa: np.ndarray        # signed curvature at each sample (> 0 turning left)
    length: float


def _compose(a, lo, w):
    """Coefficients of C(lo + w tau) in tau for the cubic with coefficients a (4,)."""
    out = np.zeros(4)
    binom = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1))
    for k in range(4):
        for m in range(k + 1):
            out[m] += a[k] * binom[k][m] * lo ** (k - m) * w ** m
    return out


def _pieces(points: np.ndarray, closed: bool, smoothing: float):
    """Cubic pieces (list of (4,), (4,)) of the parametric spline through the points."""
    Q = np.r_[points, points[:1]] if closed else points
    n = len(points)
    k = 3 if (closed or n >= 4) else n - 1
    s = n * smoothing ** 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # FITPACK's iteration notes for s > 0
        tck, _ = splprep(Q.T, s=s, k=k, per=1 if closed else 0, quiet=2)
    t, c, k = tck
    px = PPoly.from_spline((t, np.asarray(c[0]), k))
    py = PPoly.from_spline((t, np.asarray(c[1]), k))
    xs = px.x
    out = []
    for j in range(len(xs) - 1):
        lo, hi = xs[j], xs[j + 1]
        if hi - lo <= 1e-12 or lo < -1e-12 or hi > 1.0 + 1e-12:
            continue
        w = hi - lo
        ax = np.zeros(4)
        ay = np.zeros(4)
        for m in range(k + 1):
            ax[m] = px.c[k - m, j] * w ** m
            ay[m] = py.c[k - m, j] * w ** m
        out.append((ax, ay))
    return out


def _turn(c, ts):
    """Largest tangent-direction change [rad] within a segment (coefficients c, 8)."""
    _, _, dx, dy, _, _ = _eval(c[:4], c[4:], ts)
    ang = np.unwrap(np.arctan2(dy, dx))
    return float(np.max(np.abs(ang - ang[0])))


def _eval(ax, ay, t):
    x = ax[0] + t * (ax[1] + t * (ax[2] + t * ax[3]))
    y = ay[0] + t * (ay[1] + t * (ay[2] + t * ay[3]))
    dx = ax[1] + t * (2 * ax[2] + 3 * t * ax[3])
    dy = ay[1] + t * (2 * ay[2] + 3 * t * ay[3])
    ddx = 2 * ax[2] + 6 * t * ax[3]
    ddy = 2 * ay[2] + 6 * t * ay[3]
    return x, y, dx, dy, ddx, ddy


def fit_points(points: np.ndarray, closed: bool, smoothing: float = 0.0) -> Fit:
    """Spline through the points (periodic when closed), cut into short nearly straight cubics."""
    segs = []
    tt = np.linspace(0.0, 1.0, 65)
    ts = np.linspace(0.0, 1.0, SAMPLES + 1)
    for ax, ay in _pieces(points, closed, smoothing):
        x, y, dx, dy, _, _ = _eval(ax, ay, tt)
        L = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
        turn = float(np.sum(np.abs(np.diff(np.unwrap(np.arctan2(dy, dx))))))
        nsub = max(1, math.ceil(L / SEG_MAX_LEN), math.ceil(turn / SEG_MAX_TURN))
        while True:
            sub = [np.r_[_compose(ax, q / nsub, 1.0 / nsub), _compose(ay, q / nsub, 1.0 / nsub)] for q in range(nsub)]
            worst = max(_turn(c, ts) for c in sub)
            if worst <= 1.5 * SEG_MAX_TURN:
                break
            if nsub >= 256:
                x0, y0, *_ = _eval(ax, ay, 0.5)
                raise PathError(f"the fitted curve has a kink or cusp near ({x0:.2f}, {y0:.2f}) m "
                                "(it reverses direction); spread the points more evenly or use path.smoothing")
            nsub *= 4
        segs.extend(sub)
    coef = np.array(segs)
    M = len(coef)
    ts = np.linspace(0.0, 1.0, SAMPLES + 1)
    X, Y, DX, DY, DDX, DDY = _eval(coef[:, :4].T[:, :, None], coef[:, 4:].T[:, :, None], ts[None, :])
    sp = np.hypot(DX, DY)
    kap = (DX * DDY - DY * DDX) / np.maximum(sp, 1e-300) ** 3
    # chords and sag bounds: |curve - chord| <= sag, the points project inside the chord
    ax0, ay0, ax1, ay1 = X[:, 0], Y[:, 0], X[:, -1], Y[:, -1]
    L = np.hypot(ax1 - ax0, ay1 - ay0)
    ux, uy = (ax1 - ax0) / np.maximum(L, 1e-300), (ay1 - ay0) / np.maximum(L, 1e-300)
    dev = np.abs((X - ax0[:, None]) * uy[:, None] - (Y - ay0[:, None]) * ux[:, None]).max(axis=1)
    step = np.hypot(np.diff(X, axis=1), np.diff(Y, axis=1)).max(axis=1)
    sag = 1.1 * dev + np.abs(kap).max(axis=1) * step ** 2 / 4 + 1e-9 * (1.0 + L)
    ang = np.unwrap(np.arctan2(DY, DX), axis=1)
    if np.any(np.abs(ang - ang[:, :1]).max(axis=1) > math.pi / 2 * 0.99):
        raise PathError("the fitted curve turns too sharply between samples; spread the points more evenly")
    chords = np.c_[ax0, ay0, ux, uy, L, sag]
    samples = np.c_[np.r_[X[:, :-1].ravel(), X[-1, -1]], np.r_[Y[:, :-1].ravel(), Y[-1, -1]]]
    kappa = np.r_[kap[:, :-1].ravel(), kap[-1, -1]]
    arclen = np.r_[0.0, np.cumsum(np.hypot(np.diff(samples[:, 0]), np.diff(samples[:, 1])))]
    length = float(arclen[-1])
    data = np.zeros(HDR + 8 * M + 6 * M)
    data[0] = 1.0 if closed else 0.0
    data[1] = M
    data[2] = length
    t0 = np.array([DX[0, 0], DY[0, 0]])
    t1 = np.array([DX[-1, -1], DY[-1, -1]])
    data[4:6] = X[0, 0], Y[0, 0]
    data[6:8] = t0 / np.linalg.norm(t0)
    data[8:10] = X[-1, -1], Y[-1, -1]
    data[10:12] = t1 / np.linalg.norm(t1)
    data[HDR:HDR + 8 * M] = coef.ravel()
    data[HDR + 8 * M:] = chords.ravel()
    return Fit(coef=coef, data=data, samples=samples, arclen=arclen, kappa=kappa, length=length)

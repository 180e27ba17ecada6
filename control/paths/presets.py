"""Preset paths as points fitted like drawn ones: rounded rectangle, sine wave, S-curve.

The paper's circle, the line and the ellipse keep their closed-form h (analytic.py). Each
preset samples its exact shape every ``spacing`` metres; the spline through the samples
is within ~1e-4 m of the shape (the corner arcs of the rectangle are rounded off a little
more where they meet the straight sides, which have a curvature jump).
"""
from __future__ import annotations

import math

import numpy as np

from snakevhc.control.paths.spline import PointsPath

SPACING = 0.1  # [m] default distance between samples of a preset's exact shape


def _place(P, center, angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.c_[center[0] + c * P[:, 0] - s * P[:, 1], center[1] + s * P[:, 0] + c * P[:, 1]]


def _resample(P, spacing, closed):
    """Points every ``spacing`` metres (about) along the polyline P."""
    Q = np.r_[P, P[:1]] if closed else P
    acc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(Q, axis=0).T))]
    n = max(4 if closed else 2, int(round(acc[-1] / spacing)) + (0 if closed else 1))
    s = np.linspace(0.0, acc[-1], n, endpoint=not closed)
    return np.c_[np.interp(s, acc, Q[:, 0]), np.interp(s, acc, Q[:, 1])]


def _check(name, v, lo=0.0):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > lo:
        raise ValueError(f"path.{name} must be a finite number > {lo}, got {v!r}")
    return float(v)


def _spec(kind, **kw):
    d = {"kind": kind}
    for k, v in kw.items():
        d[k] = list(v) if isinstance(v, tuple) else v
    return d


def rounded_rectangle(width=5.0, height=4.0, radius=1.0, center=(0.0, 0.0), angle=0.0, reverse=False,
                      spacing=SPACING) -> PointsPath:
    """A width x height rectangle with corner arcs of ``radius`` [m], counter-clockwise."""
    width, height, radius = _check("width", width), _check("height", height), _check("radius", radius)
    if 2 * radius > min(width, height):
        raise ValueError(f"path.radius must be at most half the shorter side ({min(width, height) / 2} m), "
                         f"got {radius}")
    _check("spacing", spacing)
    a, b = width / 2 - radius, height / 2 - radius
    fine = []
    for k, (cx, cy) in enumerate(((a, -b), (a, b), (-a, b), (-a, -b))):
        phi = np.linspace(-math.pi / 2 + k * math.pi / 2, k * math.pi / 2, 64)
        fine.append(np.c_[cx + radius * np.cos(phi), cy + radius * np.sin(phi)])
    P = _resample(np.concatenate(fine), spacing, True)
    # the polyline chords of the arcs are 64 per quarter: their sag is < radius * 1e-4
    P = _place(P, center, angle)
    spec = _spec("rounded_rectangle", width=width, height=height, radius=radius, center=tuple(center),
                 angle=angle, reverse=bool(reverse))
    return _finish(P, True, spec, reverse)


def sine(amplitude=1.0, wavelength=8.0, periods=2.0, start=(0.0, 0.0), heading=0.0, reverse=False,
         spacing=SPACING) -> PointsPath:
    """y = A sin(2 pi x / wavelength) for ``periods`` wavelengths from ``start`` along ``heading`` (open)."""
    A, lam, per = _check("amplitude", amplitude), _check("wavelength", wavelength), _check("periods", periods)
    _check("spacing", spacing)
    x = np.linspace(0.0, per * lam, max(3, int(40 * per * lam / min(lam, 1.0))))
    P = _resample(np.c_[x, A * np.sin(2 * math.pi * x / lam)], spacing, False)
    P = _place(P, start, heading)
    spec = _spec("sine", amplitude=A, wavelength=lam, periods=per, start=tuple(start), heading=heading,
                 reverse=bool(reverse))
    return _finish(P, False, spec, reverse)


def s_curve(radius=2.0, turn=math.pi / 2, lead=2.0, start=(0.0, 0.0), heading=0.0, reverse=False,
            spacing=SPACING) -> PointsPath:
    """Straight ``lead``, an arc of ``radius`` turning left by ``turn`` [rad], the same turning right,
    straight ``lead``."""
    R, turn, lead = _check("radius", radius), _check("turn", turn), _check("lead", lead)
    if turn > math.pi:
        raise ValueError(f"path.turn must be at most pi (a half turn), got {turn}")
    _check("spacing", spacing)
    pts = [np.array([[0.0, 0.0], [lead, 0.0]])]
    phi = np.linspace(-math.pi / 2, -math.pi / 2 + turn, 128)
    arc1 = np.c_[lead + R * np.cos(phi), R + R * np.sin(phi)]
    end1, hd = arc1[-1], turn
    c2 = end1 - R * np.array([-math.sin(hd), math.cos(hd)])  # centre of the right-hand arc
    phi2 = np.linspace(hd + math.pi / 2, math.pi / 2, 128)
    arc2 = np.c_[c2[0] + R * np.cos(phi2), c2[1] + R * np.sin(phi2)]
    tail = arc2[-1] + np.array([[0.0, 0.0], [lead, 0.0]])
    P = _resample(np.concatenate(pts + [arc1, arc2, tail]), spacing, False)
    P = _place(P, start, heading)
    spec = _spec("s_curve", radius=R, turn=turn, lead=lead, start=tuple(start), heading=heading,
                 reverse=bool(reverse))
    return _finish(P, False, spec, reverse)


def _finish(P, closed, spec, reverse):
    keep = np.r_[True, np.hypot(*np.diff(P, axis=0).T) > 1e-9]
    P = P[keep]
    if reverse:
        P = P[::-1]
    return PointsPath(tuple(map(tuple, P)), closed, 0.0, spec=spec)


PRESETS = {
    "rounded_rectangle": (rounded_rectangle, {"width", "height", "radius", "center", "angle", "reverse", "spacing"}),
    "sine": (sine, {"amplitude", "wavelength", "periods", "start", "heading", "reverse", "spacing"}),
    "s_curve": (s_curve, {"radius", "turn", "lead", "start", "heading", "reverse", "spacing"}),
}

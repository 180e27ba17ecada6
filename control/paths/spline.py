"""A path through points: h(p) = signed distance [m] to a spline through them (section IV).

h > 0 on the left of the direction of travel, which is the order of the points; so
grad h is the left normal n and (61)'s mu_par = [[0, 1], [-1, 0]] n points along the
travel. For a counter-clockwise closed loop h > 0 inside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from snakevhc.control.paths.base import KIND_SPLINE, Path
from snakevhc.control.paths.fit import SAMPLES
from snakevhc.control.paths.spline_kernel import spline_distance, spline_eval, spline_eval_many, spline_locate
from snakevhc.control.paths.validation import PathError, validate_points


@dataclass(frozen=True, eq=True)
class PointsPath(Path):
    """A closed (>= 3 points, periodic spline) or open (>= 2) path through the points.

    The fit interpolates the points (to ~1e-9 m) when ``smoothing`` is 0; otherwise the RMS
    distance of the points from the curve is at most ``smoothing`` [m]. Open paths continue
    beyond their ends along the end tangents. Raises :class:`PathError` (a ValueError) with
    the reasons when the points cannot make a path. ``warnings`` and
    ``min_radius_of_curvature`` [m] describe the fitted curve.
    """

    points: tuple = ()
    closed: bool = True
    smoothing: float = 0.0
    spec: dict | None = field(default=None, compare=False, hash=False, repr=False)
    kind = KIND_SPLINE
    h_units = "m"

    def __post_init__(self):
        rep = validate_points(self.points, self.closed, self.smoothing)
        if not rep.ok:
            raise PathError("; ".join(r if r.startswith("path.") else "path.points: " + r for r in rep.reasons))
        object.__setattr__(self, "points", tuple((float(x), float(y)) for x, y in rep.points))
        object.__setattr__(self, "closed", bool(self.closed))
        object.__setattr__(self, "smoothing", float(self.smoothing))
        object.__setattr__(self, "_fit", rep.fit)
        object.__setattr__(self, "warnings", tuple(rep.warnings))
        object.__setattr__(self, "min_radius_of_curvature", rep.min_radius)
        object.__setattr__(self, "length", rep.length)

    # ---- kernel interface
    def data(self):
        return self._fit.data.copy()

    def eval(self, p):
        out = np.zeros(6)
        spline_eval(self._fit.data, np.zeros(8), float(p[0]), float(p[1]), out)
        return float(out[0]), out[1:3].copy(), np.array([[out[3], out[4]], [out[4], out[5]]])

    def eval_many(self, P):
        """Rows [h, h_x, h_y, h_xx, h_xy, h_yy] and the end flags at every row of P (n, 2)."""
        P = np.ascontiguousarray(P, dtype=float).reshape(-1, 2)
        out = np.zeros((len(P), 6))
        ends = spline_eval_many(self._fit.data, P, out)
        return out, ends.astype(bool)

    def signed_distance(self, P):
        """h at every row of P (n, 2) [m]."""
        return self.eval_many(P)[0][:, 0]

    def distance(self, P):
        P = np.ascontiguousarray(P, dtype=float).reshape(-1, 2)
        out = np.empty(len(P))
        spline_distance(self._fit.data, P, out)
        return out

    def progress(self, P):
        """Arc length [m] of the closest point for every row of P (closed: modulo the length; open: < 0
        before the start, > length past the end)."""
        P = np.ascontiguousarray(P, dtype=float).reshape(-1, 2)
        seg = np.zeros(len(P), dtype=np.int64)
        par = np.zeros(len(P))
        spline_locate(self._fit.data, P, seg, par)
        f = self._fit
        M = len(f.coef)
        s0 = f.arclen[::SAMPLES]
        out = np.empty(len(P))
        mid = (seg >= 0) & (seg < M)
        j = seg[mid]
        out[mid] = s0[j] + par[mid] * (s0[j + 1] - s0[j])
        out[seg < 0] = par[seg < 0]
        out[seg >= M] = f.length + par[seg >= M]
        return np.mod(out, f.length) if self.closed else out

    def end_passed(self, hint):
        return (not self.closed) and hint[0] != 0.0 and int(hint[1]) == int(self._fit.data[1])

    # ---- geometry for drawing and tests
    def sample(self, n=400):
        f = self._fit
        s = np.linspace(0.0, f.length, n)
        return np.c_[np.interp(s, f.arclen, f.samples[:, 0]), np.interp(s, f.arclen, f.samples[:, 1])]

    def curvature_samples(self):
        """(arc length, signed curvature) along the fitted curve."""
        return self._fit.arclen.copy(), self._fit.kappa.copy()

    def reversed(self) -> PointsPath:
        """The same curve travelled the other way (h changes sign)."""
        pts = self.points[::-1]
        if self.closed:
            pts = (pts[-1],) + pts[:-1]
        return PointsPath(pts, self.closed, self.smoothing)

    def to_dict(self):
        if self.spec is not None:
            return dict(self.spec)
        d = {"kind": "points", "points": [list(p) for p in self.points], "closed": self.closed}
        if self.smoothing:
            d["smoothing"] = self.smoothing
        return d

    def __hash__(self):
        return hash((self.points, self.closed, self.smoothing))


def start_pose(path: Path, s: float = 0.0, offset: float = 0.0):
    """(point, heading) at arc length s along a path's samples, ``offset`` [m] to its left."""
    S = path.sample(2000)
    seg = np.hypot(*np.diff(S, axis=0).T)
    acc = np.r_[0.0, np.cumsum(seg)]
    k = int(np.clip(np.searchsorted(acc, s), 1, len(S) - 1))
    d = S[k] - S[k - 1]
    d = d / np.linalg.norm(d)
    n = np.array([-d[1], d[0]])
    return S[k - 1] + offset * n, math.atan2(d[1], d[0])

"""Closed-form paths: the paper's circle, a straight line, an ellipse."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from snakevhc.control.paths.base import KIND_CIRCLE, KIND_ELLIPSE, KIND_LINE, Path


@dataclass(frozen=True)
class Circle(Path):
    """The paper's circle h(p) = |p - c|^2 - R^2 (units m^2, section IX)."""

    radius: float = 2.0
    center: tuple[float, float] = (0.0, 0.0)
    direction: int = 1
    kind = KIND_CIRCLE
    h_units = "m^2"

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"path.radius must be a finite number > 0, got {self.radius!r}")
        _check_direction(self.direction)

    def data(self):
        return np.array([self.center[0], self.center[1], self.radius, self.direction], dtype=np.float64)

    def eval(self, p):
        d = np.asarray(p, float) - np.asarray(self.center)
        s = self.direction
        return float(s * (d @ d - self.radius**2)), s * 2.0 * d, s * 2.0 * np.eye(2)

    def reversed(self) -> Circle:
        """The same circle travelled the other way (h changes sign; direction = -1 is counter-clockwise)."""
        return Circle(self.radius, self.center, -self.direction)

    def distance(self, P):
        d = np.asarray(P, float) - np.asarray(self.center)
        return np.abs(np.hypot(d[:, 0], d[:, 1]) - self.radius)

    def sample(self, n=400):
        # direction of travel of (61): clockwise, mu_par = [[0,1],[-1,0]] grad h
        s = -self.direction * np.linspace(0.0, 2 * np.pi, n)
        return np.c_[self.center[0] + self.radius * np.cos(s), self.center[1] + self.radius * np.sin(s)]

    def to_dict(self):
        d = {"kind": "circle", "radius": self.radius, "center": list(self.center)}
        if self.direction != 1:
            d["direction"] = self.direction
        return d


@dataclass(frozen=True)
class Line(Path):
    """A straight line through ``point`` with travel direction ``heading``: h = n.(p - p0) in m.

    The paper's line h(p) = [0 1] p is ``Line(point=(0, 0), heading=0)``.
    """

    point: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    kind = KIND_LINE
    h_units = "m"

    def __post_init__(self):
        if not math.isfinite(self.heading):
            raise ValueError(f"path.heading must be finite, got {self.heading!r}")

    @property
    def normal(self):
        # mu_par = [[0,1],[-1,0]] n must point along the heading
        return np.array([-math.sin(self.heading), math.cos(self.heading)])

    def data(self):
        n = self.normal
        return np.array([self.point[0], self.point[1], n[0], n[1]], dtype=np.float64)

    def eval(self, p):
        n = self.normal
        return float(n @ (np.asarray(p, float) - np.asarray(self.point))), n.copy(), np.zeros((2, 2))

    def distance(self, P):
        return np.abs((np.asarray(P, float) - np.asarray(self.point)) @ self.normal)

    def reversed(self) -> Line:
        """The same line travelled the other way."""
        return Line(self.point, (self.heading + 2 * math.pi) % (2 * math.pi) - math.pi)

    def sample(self, n=400, half_length=20.0):
        d = np.array([math.cos(self.heading), math.sin(self.heading)])
        s = np.linspace(-half_length, half_length, n)
        return np.asarray(self.point) + s[:, None] * d

    def to_dict(self):
        return {"kind": "line", "point": list(self.point), "heading": self.heading}


@dataclass(frozen=True)
class Ellipse(Path):
    """An ellipse h(p) = (x'/a)^2 + (y'/b)^2 - 1 in its own rotated frame (dimensionless h)."""

    a: float = 3.0
    b: float = 2.0
    center: tuple[float, float] = (0.0, 0.0)
    angle: float = 0.0
    direction: int = 1
    kind = KIND_ELLIPSE
    h_units = "1"

    def __post_init__(self):
        for name in ("a", "b"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"path.{name} must be a finite number > 0, got {v!r}")
        _check_direction(self.direction)

    def data(self):
        return np.array([self.center[0], self.center[1], self.a, self.b,
                         math.cos(self.angle), math.sin(self.angle), self.direction], dtype=np.float64)

    def reversed(self) -> Ellipse:
        """The same ellipse travelled the other way (h changes sign)."""
        return Ellipse(self.a, self.b, self.center, self.angle, -self.direction)

    def eval(self, p):
        c, s = math.cos(self.angle), math.sin(self.angle)
        R = np.array([[c, s], [-s, c]])  # world -> ellipse frame
        q = R @ (np.asarray(p, float) - np.asarray(self.center))
        Dg = np.diag([2 / self.a**2, 2 / self.b**2])
        h = (q[0] / self.a) ** 2 + (q[1] / self.b) ** 2 - 1.0
        s = self.direction
        return float(s * h), s * (R.T @ (Dg @ q)), s * (R.T @ Dg @ R)

    def _points(self, t):
        c, s = math.cos(self.angle), math.sin(self.angle)
        x, y = self.a * np.cos(t), self.b * np.sin(t)
        return np.c_[self.center[0] + c * x - s * y, self.center[1] + s * x + c * y]

    def distance(self, P, chunk=65536):
        """Euclidean distance to the ellipse: grid start, then Newton on the foot-point angle."""
        P = np.asarray(P, float)
        c, s = math.cos(self.angle), math.sin(self.angle)
        d = P - np.asarray(self.center)
        qx, qy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        a, b = self.a, self.b
        grid = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        out = np.empty(len(P))
        for i0 in range(0, len(P), chunk):
            x, y = qx[i0:i0 + chunk], qy[i0:i0 + chunk]
            d2 = (a * np.cos(grid)[None, :] - x[:, None]) ** 2 + (b * np.sin(grid)[None, :] - y[:, None]) ** 2
            t = grid[np.argmin(d2, axis=1)]
            for _ in range(12):
                ct, st = np.cos(t), np.sin(t)
                ex, ey = a * ct - x, b * st - y
                g1 = -ex * a * st + ey * b * ct
                g2 = a * a * st * st - ex * a * ct + b * b * ct * ct - ey * b * st
                step = np.where(g2 > 0, g1 / np.where(g2 > 0, g2, 1.0), 0.0)
                t = t - np.clip(step, -0.1, 0.1)
            out[i0:i0 + chunk] = np.hypot(a * np.cos(t) - x, b * np.sin(t) - y)
        return out

    def sample(self, n=400):
        return self._points(-self.direction * np.linspace(0, 2 * np.pi, n))

    def to_dict(self):
        d = {"kind": "ellipse", "a": self.a, "b": self.b, "center": list(self.center), "angle": self.angle}
        if self.direction != 1:
            d["direction"] = self.direction
        return d


def _check_direction(d):
    if d not in (1, -1) or isinstance(d, bool):
        raise ValueError(f"path.direction must be 1 or -1, got {d!r}")

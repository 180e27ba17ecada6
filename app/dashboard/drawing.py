"""Draw mode: points clicked on the ground become a fitted path, previewed before it applies."""
from __future__ import annotations

import math

import numpy as np

from snakevhc.control.paths.spline import PointsPath
from snakevhc.control.paths.validation import validate_points

MIN_GAP = 1e-3  # [m] a click this close to the last point repeats it (a double click is two clicks)


def mm(v: float) -> str:
    """A coordinate in metres to the millimetre, never "-0.000"."""
    return f"{round(float(v), 3) + 0.0:.3f}"


def ground_hit(origin, direction):
    """The point where a click ray meets the ground z = 0, or None if it never does."""
    o = np.asarray(origin, float)
    d = np.asarray(direction, float)
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))) or abs(d[2]) < 1e-12:
        return None
    s = -o[2] / d[2]
    if s <= 0:
        return None
    p = o + s * d
    if not np.all(np.abs(p[:2]) < 1e4):
        return None
    return float(p[0]), float(p[1])


class DrawState:
    """The points being drawn and the fitted preview (not yet applied)."""

    def __init__(self):
        self.points: list[tuple[float, float]] = []
        self.preview: PointsPath | None = None
        self.message = ""

    def add(self, xy) -> bool:
        if self.preview is not None:
            self.preview = None  # editing again after a preview
        if self.points and math.dist(self.points[-1], xy) < MIN_GAP:
            return False
        self.points.append((float(xy[0]), float(xy[1])))
        return True

    def undo(self):
        self.preview = None
        if self.points:
            self.points.pop()

    def clear(self):
        self.points.clear()
        self.preview = None
        self.message = ""

    def reverse(self):
        self.points.reverse()
        if self.preview is not None:
            self.preview = self.preview.reversed()

    def finish(self, closed: bool) -> tuple[bool, str]:
        """Fit the points; (True, warnings) with a preview, or (False, the reasons) and no preview."""
        rep = validate_points(self.points, closed)
        if not rep.ok:
            self.preview = None
            self.message = f"refused: {rep.message()}"
            return False, self.message
        try:
            self.preview = PointsPath(tuple(self.points), closed)
        except ValueError as exc:
            self.preview = None
            self.message = f"refused: {exc}"
            return False, self.message
        w = "; ".join(self.preview.warnings)
        self.message = (f"preview: {'closed' if closed else 'open'} path through {len(self.points)} points, "
                        f"length {self.preview.length:.2f} m, "
                        f"tightest radius {_radius(self.preview.min_radius_of_curvature)}"
                        + (f" — warning: {w}" if w else ""))
        return True, self.message

    def path_table(self) -> dict | None:
        """The [path] table of the preview (what params receives), or None."""
        if self.preview is None:
            return None
        return {"kind": "points", "points": [list(p) for p in self.preview.points], "closed": self.preview.closed}


def _radius(r: float) -> str:
    return f"{r:.2f} m" if math.isfinite(r) else "none (straight)"

"""Paths as implicit curves h(p) = 0 (section IV); each kind is one small class."""
from snakevhc.control.paths.base import Path, KIND_CIRCLE, KIND_LINE, KIND_ELLIPSE, KIND_SPLINE
from snakevhc.control.paths.analytic import Circle, Line, Ellipse
from snakevhc.control.paths.kernel import path_eval, HINT_SIZE

__all__ = [
    "Path", "Circle", "Line", "Ellipse", "path_eval", "HINT_SIZE",
    "KIND_CIRCLE", "KIND_LINE", "KIND_ELLIPSE", "KIND_SPLINE",
]

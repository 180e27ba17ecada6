"""Paths as implicit curves h(p) = 0 (section IV); each kind is one small class."""
from snakevhc.control.paths.base import Path, KIND_CIRCLE, KIND_LINE, KIND_ELLIPSE, KIND_SPLINE
from snakevhc.control.paths.analytic import Circle, Line, Ellipse
from snakevhc.control.paths.kernel import path_eval, HINT_SIZE
from snakevhc.control.paths.spline import PointsPath, start_pose
from snakevhc.control.paths.validation import PathError, PathReport, validate_points, MIN_TURN_RADIUS
from snakevhc.control.paths.presets import rounded_rectangle, sine, s_curve, PRESETS

__all__ = [
    "Path", "Circle", "Line", "Ellipse", "path_eval", "HINT_SIZE",
    "KIND_CIRCLE", "KIND_LINE", "KIND_ELLIPSE", "KIND_SPLINE",
    "PointsPath", "start_pose", "PathError", "PathReport", "validate_points", "MIN_TURN_RADIUS",
    "rounded_rectangle", "sine", "s_curve", "PRESETS",
]

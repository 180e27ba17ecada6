"""Paths as implicit curves h(p) = 0 (section IV); each kind is one small class."""
from snakevhc.control.paths.analytic import Circle, Ellipse, Line
from snakevhc.control.paths.base import KIND_CIRCLE, KIND_ELLIPSE, KIND_LINE, KIND_SPLINE, Path
from snakevhc.control.paths.kernel import HINT_SIZE, path_eval
from snakevhc.control.paths.presets import PRESETS, rounded_rectangle, s_curve, sine
from snakevhc.control.paths.spline import PointsPath, start_pose
from snakevhc.control.paths.validation import MIN_TURN_RADIUS, PathError, PathReport, validate_points

__all__ = [
    "Path", "Circle", "Line", "Ellipse", "path_eval", "HINT_SIZE",
    "KIND_CIRCLE", "KIND_LINE", "KIND_ELLIPSE", "KIND_SPLINE",
    "PointsPath", "start_pose", "PathError", "PathReport", "validate_points", "MIN_TURN_RADIUS",
    "rounded_rectangle", "sine", "s_curve", "PRESETS",
]

"""Scenario path kinds for drawn paths and presets: ``[path] kind = "points"`` and preset names.

Imported by app/scenario.py at the end; each builder turns a [path] table into a Path and
raises ValueError (wrapped into ScenarioError there) with a message naming the field.
"""
from __future__ import annotations

from snakevhc.app.scenario import ScenarioError, _num, _pair, register_path_kind
from snakevhc.control.paths.presets import PRESETS
from snakevhc.control.paths.spline import PointsPath

PAIR_KEYS = {"center", "start"}


def _bool(d, k, default):
    v = d.get(k, default)
    if not isinstance(v, bool):
        raise ScenarioError(f"path.{k} must be true or false, got {v!r}")
    return v


def build_points(d: dict) -> PointsPath:
    """[path] kind = "points", points = [[x, y], ...], closed = true|false, smoothing [m], reverse."""
    if "points" not in d:
        raise ScenarioError("path.points is required for kind 'points': a list of [x, y] pairs in metres")
    pts = d["points"]
    if not isinstance(pts, (list, tuple)) or not all(isinstance(p, (list, tuple)) and len(p) == 2 for p in pts):
        raise ScenarioError("path.points must be a list of [x, y] pairs in metres")
    closed = _bool(d, "closed", True)
    smoothing = _num(d, "smoothing", 0.0)
    path = PointsPath(tuple(tuple(p) for p in pts), closed, smoothing)
    if _bool(d, "reverse", False):
        path = path.reversed()
        path = PointsPath(path.points, path.closed, path.smoothing, spec=dict(d, kind="points"))
    return path


def _preset_builder(kind, fn):
    def build(d):
        kw = {}
        for k, v in d.items():
            if k in PAIR_KEYS:
                kw[k] = _pair(d, k, None)
            elif k == "reverse":
                kw[k] = _bool(d, k, False)
            else:
                kw[k] = _num(d, k, None)
        return fn(**kw)
    build.__doc__ = f"[path] kind = {kind!r}: {fn.__doc__}"
    return build


register_path_kind("points", build_points, {"points", "closed", "smoothing", "reverse"})
for _kind, (_fn, _keys) in PRESETS.items():
    register_path_kind(_kind, _preset_builder(_kind, _fn), _keys)

"""The VHC with the paper's gains follows every preset and drawn paths."""
from __future__ import annotations

import math

import numpy as np
import pytest

from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation, simulate
from snakevhc.app.scenario import ScenarioError, build_path, from_dict
from snakevhc.control.paths import PointsPath, start_pose
from snakevhc.control.paths.validation import MIN_TURN_RADIUS, steady_offset

BLOB = [[1.5, 0.0], [1.1, 0.8], [0.0, 1.0], [-1.1, 0.85], [-1.5, 0.1], [-1.0, -0.8], [0.1, -1.0], [1.1, -0.75]]
# a concave hand-drawn loop, about 5.5 m x 3.5 m, 12 points
KIDNEY = [[2.5, 0.0], [2.2, 1.2], [1.0, 1.8], [-0.5, 1.6], [-1.8, 1.8], [-2.8, 1.0], [-2.9, -0.4], [-2.0, -1.5],
          [-0.5, -1.7], [0.3, -1.3], [1.2, -1.5], [2.2, -1.1]]
RMS_MAX = 0.05  # [m] acceptance: steady-state RMS distance
STRIDE = 50     # distance evaluated every 50 ms (the Ellipse's reference distance is slow)


def _run(path_d, p0, theta0, duration):
    sc = from_dict({"duration": duration, "path": path_d, "initial": {"theta": float(theta0), "p": list(p0)}})
    return simulate(sc)


def _dist(res, t0, t1=math.inf):
    R = res.records
    w = (R[:, 0] >= t0) & (R[:, 0] <= t1)
    P = R[w][::STRIDE][:, [REC["px"], REC["py"]]]
    return res.scenario.path.distance(P)


def _bounded(res, t_steady=120.0):
    """No divergence; compensators bounded over the run and small in steady state."""
    R = res.records
    assert res.ok, res.message
    assert np.all(np.isfinite(R))
    assert np.max(np.abs(R[:, REC["phi0"]])) < 1.2  # the runaway limit is pi/2
    assert np.max(np.abs(R[:, REC["lam_dot"]])) < 15.0
    S = R[R[:, 0] >= t_steady]
    assert np.max(np.abs(S[:, REC["phi0"]])) < 0.7
    assert np.max(np.abs(S[:, REC["lam_dot"]])) < 8.0


def _offset_start(path_d, s=0.5, off=-1.5):
    """A start ``off`` metres to the left of the path (negative: right), ``s`` along it, heading along."""
    p0, hd = start_pose(build_path(path_d), s, off)
    return p0, hd


CASES = {
    # name: (path table, start p, start theta, duration)
    "paper-circle": ({"kind": "circle"}, (-4.0, 1.0), 0.0, 220.0),
    "line": ({"kind": "line"}, (-4.0, -1.5), 0.0, 220.0),
    "ellipse": ({"kind": "ellipse"}, *_offset_start({"kind": "ellipse"}), 220.0),
    "rounded_rectangle": ({"kind": "rounded_rectangle"}, *_offset_start({"kind": "rounded_rectangle"}), 220.0),
    "sine": ({"kind": "sine"}, *_offset_start({"kind": "sine"}, off=1.8), 300.0),
    "kidney-from-inside": ({"kind": "points", "points": KIDNEY, "closed": True}, (0.5, -0.2), 3.0, 220.0),
    "kidney-from-outside": ({"kind": "points", "points": KIDNEY, "closed": True}, (4.0, 0.0), 1.57, 220.0),
}


@pytest.mark.parametrize("name", list(CASES))
def test_preset_or_drawn_path_converges_from_off_the_path(name):
    path_d, p0, th0, T = CASES[name]
    res = _run(path_d, p0, th0, T)
    _bounded(res)
    d0 = res.scenario.path.distance(np.array([p0]))[0]
    assert 1.0 <= d0 <= 2.2  # started 1-2 m off (the paper's circle start is 2.1 m off)
    d = _dist(res, 120.0)
    assert math.sqrt(np.mean(d ** 2)) <= RMS_MAX
    assert np.max(d) < 2.5 * RMS_MAX


def test_drawn_blob_600s_converges_travels_in_point_order_and_stays():
    """8 hand-placed points around a 3 m x 2 m blob, 600 s."""
    path_d = {"kind": "points", "points": BLOB, "closed": True}
    res = _run(path_d, (-3.0, 1.0), 0.0, 600.0)
    _bounded(res)
    path = res.scenario.path
    assert 1.0 <= path.distance(np.array([[-3.0, 1.0]]))[0] <= 2.0
    for t0, t1 in ((300.0, 450.0), (450.0, 600.0)):  # no slow divergence
        d = _dist(res, t0, t1)
        assert math.sqrt(np.mean(d ** 2)) <= RMS_MAX
    R = res.records
    assert np.max(np.abs(R[R[:, 0] >= 300, REC["phi0"]])) < 0.6
    # travel direction: the order of the points (counter-clockwise here), about 2 laps
    s = path.progress(R[::1000][:, [REC["px"], REC["py"]]])
    ds = np.diff(s)
    ds = (ds + path.length / 2) % path.length - path.length / 2
    laps = ds[60:].sum() / path.length
    assert laps > 1.0 and np.mean(ds[60:] > 0) > 0.95


def test_reversed_path_is_travelled_the_other_way():
    path = PointsPath(BLOB, True)
    rev = path.reversed()
    res = _run(rev.to_dict(), (-3.0, 1.0), math.pi, 200.0)
    _bounded(res)
    d = _dist(res, 120.0)
    assert math.sqrt(np.mean(d ** 2)) <= RMS_MAX
    s = path.progress(res.records[::1000][:, [REC["px"], REC["py"]]])
    ds = np.diff(s)
    ds = (ds + path.length / 2) % path.length - path.length / 2
    assert ds[60:].sum() < -0.3 * path.length


def test_open_s_curve_end_is_reported_and_the_tangent_followed():
    path_d = {"kind": "s_curve"}
    p0, hd = _offset_start(path_d)
    res = _run(path_d, p0, hd, 430.0)
    _bounded(res)
    R = res.records
    end = R[:, REC["end_passed"]] > 0
    assert end.any() and not end[: len(end) // 2].any()
    t_end = R[np.argmax(end), 0]
    assert np.all(end[R[:, 0] >= t_end + 5.0])  # once past, it stays past
    d = _dist(res, 120.0, t_end)
    assert math.sqrt(np.mean(d ** 2)) <= RMS_MAX
    after = np.abs(R[R[:, 0] >= t_end + 10.0, REC["h"]])  # on the straight continuation
    assert math.sqrt(np.mean(after ** 2)) <= RMS_MAX


def _circle_points(R, spacing=0.1):
    n = max(16, int(2 * math.pi * R / spacing))
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return (np.c_[R * np.cos(a), R * np.sin(a)]).tolist()


def test_turn_radius_limit_measured():
    """The warning limits: offset ~ 0.6 m v / (K_tran R) in a steady turn (5 cm at 1 m), and the
    CM cannot circle tighter than ~0.4 m, so a 0.3 m circle is not followed."""
    for R, check in ((1.0, "offset"), (0.3, "limit")):
        res = _run({"kind": "points", "points": _circle_points(R), "closed": True}, (0.0, -R), 0.0, 200.0)
        _bounded(res)
        Rec = res.records[res.records[:, 0] >= 100.0]
        r = np.hypot(Rec[:, REC["px"]], Rec[:, REC["py"]])
        if check == "offset":
            assert np.mean(r - R) == pytest.approx(steady_offset(R), rel=0.2)
        else:
            assert 0.38 <= np.mean(r) < MIN_TURN_RADIUS


def test_live_path_change_to_a_drawn_path_and_bad_points_keep_the_old_one():
    sc = from_dict({"duration": 600.0, "path": {"kind": "circle"}, "initial": {"theta": 0.0, "p": [-4.0, 1.0]}})
    sim = Simulation(sc)
    sim.advance(30000)
    with pytest.raises(ScenarioError, match=r"path\.points"):
        sc.with_overrides({"path": {"kind": "points", "points": [[0, 0], [2, 2], [2, 0], [0, 2]], "closed": True}})
    assert sim.path == sc.path
    new = sc.with_overrides({"path": {"kind": "points", "points": KIDNEY, "closed": True}})
    sim.update(new)
    assert np.all(sim.hint == 0)
    rec = sim.advance(200000)
    assert sim.status == 0 and len(rec) == 200000
    d = new.path.distance(rec[120000::STRIDE][:, [REC["px"], REC["py"]]])
    assert math.sqrt(np.mean(d ** 2)) <= RMS_MAX

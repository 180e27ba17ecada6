"""Geometry of drawn paths: signed distance, its derivatives, the fit, validation, presets."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from snakevhc.app.scenario import ScenarioError, build_path, from_dict, load_scenario
from snakevhc.control.paths import (
    HINT_SIZE,
    KIND_SPLINE,
    Circle,
    Ellipse,
    Line,
    PathError,
    PointsPath,
    path_eval,
    rounded_rectangle,
    s_curve,
    sine,
    validate_points,
)
from snakevhc.control.paths.spline_kernel import HDR
from snakevhc.control.paths.validation import ACCURATE_TURN_RADIUS, MIN_TURN_RADIUS

BLOB = [[1.5, 0.0], [1.1, 0.8], [0.0, 1.0], [-1.1, 0.85], [-1.5, 0.1], [-1.0, -0.8], [0.1, -1.0], [1.1, -0.75]]
FIT_TOL = 1e-9  # [m] the fit passes this close to every point when smoothing = 0
SETTINGS = settings(deadline=None, max_examples=120, suppress_health_check=[HealthCheck.too_slow,
                                                                            HealthCheck.filter_too_much])


# ---- strategies: star-shaped closed blobs and graph-like open curves, placed anywhere
@st.composite
def closed_paths(draw):
    n = draw(st.integers(5, 40))
    R0 = draw(st.floats(1.0, 5.0))
    amp = draw(st.floats(0.0, 0.3))
    m = draw(st.integers(1, 4))
    ph = draw(st.floats(0, 2 * math.pi))
    aspect = draw(st.floats(0.6, 1.6))
    jit = draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n))
    ang = (np.arange(n) + np.array(jit)) * 2 * math.pi / n
    r = R0 * (1 + amp * np.sin(m * ang + ph))
    rot = draw(st.floats(-math.pi, math.pi))
    c = draw(st.tuples(st.floats(-20, 20), st.floats(-20, 20)))
    P = np.c_[aspect * r * np.cos(ang), r * np.sin(ang)]
    P = P @ np.array([[math.cos(rot), math.sin(rot)], [-math.sin(rot), math.cos(rot)]]) + np.array(c)
    if draw(st.booleans()):
        P = P[::-1]
    rep = validate_points(P, True)
    assume(rep.ok and rep.min_radius > 0.05)
    return PointsPath(P, True)


@st.composite
def open_paths(draw):
    n = draw(st.integers(2, 30))
    dx = draw(st.lists(st.floats(0.3, 1.5), min_size=n - 1, max_size=n - 1))
    x = np.r_[0.0, np.cumsum(dx)]
    A = draw(st.floats(0.0, 1.5))
    lam = draw(st.floats(3.0, 12.0))
    y = A * np.sin(2 * math.pi * x / lam)
    rot = draw(st.floats(-math.pi, math.pi))
    P = np.c_[x, y] @ np.array([[math.cos(rot), math.sin(rot)], [-math.sin(rot), math.cos(rot)]])
    rep = validate_points(P, False)
    assume(rep.ok and rep.min_radius > 0.05)
    return PointsPath(P, False)


any_path = st.one_of(closed_paths(), open_paths())


def _box(path, margin=3.0):
    S = path.sample(200)
    return S.min(axis=0) - margin, S.max(axis=0) + margin


def _brute_distance(path, Q):
    """Distance from Q to the densely sampled curve (polyline; rays added for open paths)."""
    S = path._fit.samples
    segs = [(S[:-1], S[1:])]
    if not path.closed:
        d = path.data()
        segs.append((d[4:6][None] - 1e4 * d[6:8][None], d[4:6][None]))
        segs.append((d[8:10][None], d[8:10][None] + 1e4 * d[10:12][None]))
    best = np.full(len(Q), np.inf)
    for A, B in segs:
        AB = B - A
        L2 = np.maximum(np.sum(AB * AB, axis=1), 1e-300)
        V = Q[:, None, :] - A[None]
        s = np.clip(np.sum(V * AB[None], axis=2) / L2[None], 0.0, 1.0)
        D = np.hypot(V[..., 0] - s * AB[None, :, 0], V[..., 1] - s * AB[None, :, 1])
        best = np.minimum(best, D.min(axis=1))
    return best


def _sample_tol(path):
    """Polyline-vs-curve error bound of the fit's samples (the chords' sag)."""
    return float(path.data()[HDR + 8 * len(path._fit.coef):].reshape(-1, 6)[:, 5].max()) + 1e-9


# ---- properties
@SETTINGS
@given(any_path, st.integers(0, 2**31 - 1))
def test_signed_distance_is_1_lipschitz(path, seed):
    lo, hi = _box(path)
    Q = np.random.default_rng(seed).uniform(lo, hi, (60, 2))
    h = np.array([path.eval(q)[0] for q in Q])  # cold hint each: the global search
    D = np.hypot(Q[:, None, 0] - Q[None, :, 0], Q[:, None, 1] - Q[None, :, 1])
    assert np.all(np.abs(h[:, None] - h[None, :]) <= D + 1e-9)


@SETTINGS
@given(any_path, st.integers(0, 2**31 - 1))
def test_distance_is_the_true_closest_distance_warm_or_cold(path, seed):
    """|h| equals the brute-force distance, whether the hint is warm (a random walk with
    jumps, as a moving robot and a teleport) or cold."""
    rng = np.random.default_rng(seed)
    lo, hi = _box(path)
    steps = rng.normal(0, 0.05, (300, 2))
    steps[rng.random(300) < 0.03] *= 60.0
    Q = np.clip(rng.uniform(lo, hi) + np.cumsum(steps, axis=0), lo, hi)
    warm, _ = path.eval_many(Q)
    cold = np.array([path.eval(q)[0] for q in Q])
    np.testing.assert_allclose(warm[:, 0], cold, atol=1e-9)
    brute = _brute_distance(path, Q)
    S = path._fit.samples
    vertex = np.min(np.hypot(Q[:, None, 0] - S[None, :, 0], Q[:, None, 1] - S[None, :, 1]), axis=1)
    assert np.all(np.abs(cold) <= vertex + 1e-9)
    np.testing.assert_allclose(np.abs(cold), brute, atol=_sample_tol(path))
    np.testing.assert_allclose(path.distance(Q), np.abs(cold), atol=1e-12)


@SETTINGS
@given(any_path, st.integers(0, 2**31 - 1))
def test_gradient_is_unit_normal_and_h_changes_sign_across(path, seed):
    rng = np.random.default_rng(seed)
    S = path.sample(400)
    if not path.closed:
        S = S[5:-5]  # away from where the curvature jumps to the straight continuations
    k = rng.integers(0, len(S) - 1, 20)
    rmin = path.min_radius_of_curvature
    eps = min(0.01, 0.2 * rmin)
    for c in S[k]:
        h0, g, _ = path.eval(c)
        assert abs(h0) < 1e-3
        assert abs(np.hypot(*g) - 1.0) < 1e-12
        n = g
        assert path.eval(c + eps * n)[0] > 0 > path.eval(c - eps * n)[0]
        # near the curve: gradient and Hessian agree with finite differences
        p = c + rng.uniform(-0.3, 0.3) * min(rmin, 1.0) * n
        if not path.closed and not 1e-3 < path.progress(p)[0] < path.length - 1e-3:
            continue  # the Hessian jumps where the curve meets its straight continuation
        h, g, H = path.eval(p)
        e = 1e-6
        fd = np.array([(path.eval(p + e * u)[0] - path.eval(p - e * u)[0]) / (2 * e) for u in np.eye(2)])
        np.testing.assert_allclose(g, fd, atol=1e-6)
        fdH = np.array([(path.eval(p + e * u)[1] - path.eval(p - e * u)[1]) / (2 * e) for u in np.eye(2)])
        np.testing.assert_allclose(H, fdH.T, atol=1e-4 * (1 + np.abs(H).max()))


@SETTINGS
@given(any_path)
def test_fit_passes_through_the_points(path):
    h, _ = path.eval_many(np.array(path.points))
    assert np.max(np.abs(h[:, 0])) <= FIT_TOL


@settings(deadline=None, max_examples=40)
@given(closed_paths(), st.floats(0.001, 0.05), st.integers(0, 2**31 - 1))
def test_smoothing_keeps_the_stated_rms_tolerance(path, sm, seed):
    P = np.array(path.points) + np.random.default_rng(seed).normal(0, sm, (len(path.points), 2))
    rep = validate_points(P, True, sm)
    assume(rep.ok)
    sp = PointsPath(P, True, sm)
    h, _ = sp.eval_many(P)
    assert math.sqrt(np.mean(h[:, 0] ** 2)) <= sm * (1 + 1e-6)


# ---- direction of travel, reversal, the open ends
def _travel(path, S):
    """Travel direction of (61), [[0, 1], [-1, 0]] grad h, at points S."""
    out, _ = path.eval_many(S)
    return np.c_[out[:, 2], -out[:, 1]]


@pytest.mark.parametrize("closed", [True, False])
def test_travel_follows_the_order_of_the_points_and_reverses(closed):
    path = PointsPath(BLOB, closed)
    S = path.sample(300)[2:-2]
    fwd = np.diff(S, axis=0)
    assert np.all(np.sum(_travel(path, S[:-1]) * fwd, axis=1) > 0)
    rev = path.reversed()
    assert rev.closed == closed
    assert np.all(np.sum(_travel(rev, S[:-1]) * fwd, axis=1) < 0)
    Q = np.random.default_rng(1).uniform(-3, 3, (200, 2))
    np.testing.assert_allclose(rev.signed_distance(Q), -path.signed_distance(Q), atol=1e-9)
    # sample() runs in the order of the points
    s = path.progress(np.array(path.points[1:]))
    assert np.all(np.diff(s) > 0) and 0 < s[0] < s[-1] <= path.length + 1e-9


def test_counter_clockwise_loop_is_positive_inside():
    path = PointsPath(BLOB, True)
    assert path.eval([0.0, 0.0])[0] == pytest.approx(1.0, abs=0.05)
    assert path.eval([5.0, 0.0])[0] == pytest.approx(-3.5, abs=0.01)


def test_open_path_continues_along_its_end_tangents_and_flags_the_end():
    path = sine(amplitude=1.0, wavelength=8.0, periods=1.0)
    d = path.data()
    E, T = d[8:10], d[10:12]
    n = np.array([-T[1], T[0]])
    hint = np.zeros(HINT_SIZE)
    out = np.zeros(6)
    for s, off in ((0.5, 0.3), (3.0, -1.0), (10.0, 2.0)):
        q = E + s * T + off * n
        assert path_eval(KIND_SPLINE, d, hint, q[0], q[1], out) == 1
        assert out[0] == pytest.approx(off, abs=1e-9)
        np.testing.assert_allclose(out[1:3], n, atol=1e-12)
        assert path.end_passed(hint)
    q = np.array([4.0, 0.5])
    assert path_eval(KIND_SPLINE, d, hint, q[0], q[1], out) == 0
    assert not path.end_passed(hint)
    # before the start: the start tangent's line, no end flag
    S0, T0 = d[4:6], d[6:8]
    q = S0 - 2.0 * T0 + 0.7 * np.array([-T0[1], T0[0]])
    assert path_eval(KIND_SPLINE, d, np.zeros(HINT_SIZE), q[0], q[1], out) == 0
    assert out[0] == pytest.approx(0.7, abs=1e-9)


def test_all_zero_hint_is_a_global_search():
    path = PointsPath(BLOB, True)
    d = path.data()
    out = np.zeros(6)
    for q in np.random.default_rng(3).uniform(-6, 6, (200, 2)):
        path_eval(KIND_SPLINE, d, np.zeros(HINT_SIZE), q[0], q[1], out)
        assert abs(out[0]) == pytest.approx(_brute_distance(path, q[None])[0], abs=_sample_tol(path))


def test_analytic_kernels_unchanged():
    for path in (Circle(2.0, (0.5, -1.0)), Line((1.0, 2.0), 0.3), Ellipse(3.0, 2.0, (1.0, 0.0), 0.4)):
        out = np.zeros(6)
        for q in np.random.default_rng(0).uniform(-4, 4, (20, 2)):
            assert path_eval(path.kind, path.data(), np.zeros(HINT_SIZE), q[0], q[1], out) == 0
            h, g, H = path.eval(q)
            np.testing.assert_allclose(out, [h, g[0], g[1], H[0, 0], H[0, 1], H[1, 1]], atol=1e-12)


# ---- validation: clear reasons, never a crash
@pytest.mark.parametrize("points, closed, words", [
    ([[0, 0], [1, 0]], True, "at least 3"),
    ([[0, 0]], False, "at least 2"),
    ([], False, "shape"),
    ([[0, 0], [1, 1], [1, 1], [2, 0]], False, "repeated"),
    ([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0.0]], True, "repeats point"),
    ([[0, 0], [0.001, 0], [0.002, 0.001]], True, "zero length"),
    ([[0, 0], [2, 2], [2, 0], [0, 2]], True, "crosses itself"),
    ([[0, 0], [1, 0], [2, 0]], True, "one straight line"),
    ([[0, 0], [3, 0], [3, 3], [0, 3], [0, 1], [1, 1]], False, "continuation"),
    ([[0, 0], [1, float("nan")]], False, "finite"),
    ("not points", False, "pairs"),
    (None, True, "pairs"),
    ([[0, 0], [1, "a"], [2, 2]], True, "pairs"),
    ([[0, 0], [1, 0], [1, 1]], "yes", "true or false"),
])
def test_validation_reasons(points, closed, words):
    rep = validate_points(points, closed)
    assert not rep.ok
    assert any(words in r for r in rep.reasons), rep.reasons
    with pytest.raises(PathError, match="path"):
        PointsPath(points, closed)


def test_open_end_tangent_pointing_back_across_the_path_is_refused():
    # a hook whose end tangent points back through the start of the path
    pts = [[0, 0], [4, 0], [5, 1], [4, 2], [2, 1.5], [1.5, 1.0]]
    rep = validate_points(pts, False)
    assert not rep.ok and any("continuation" in r for r in rep.reasons), rep.reasons


def test_tight_corners_warn_with_the_minimum_radius():
    square = [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]]
    rep = validate_points(square, True)
    assert rep.ok and rep.min_radius < MIN_TURN_RADIUS
    assert any(f"{rep.min_radius:.2f} m" in w for w in rep.warnings)
    big = [[0, 0], [6, 0], [6, 6], [0, 6]]
    rep = validate_points(big, True)
    assert rep.ok and rep.min_radius > ACCURATE_TURN_RADIUS and not rep.warnings
    path = PointsPath(square, True)
    assert path.min_radius_of_curvature == pytest.approx(validate_points(square, True).min_radius)
    assert path.warnings


def test_closing_point_equal_to_the_first_is_dropped():
    a = PointsPath(BLOB + [BLOB[0]], True)
    assert a == PointsPath(BLOB, True)


# ---- scenarios and presets
def test_scenario_points_and_presets_round_trip(tmp_path):
    for d in ({"kind": "points", "points": BLOB, "closed": True},
              {"kind": "points", "points": BLOB[:5], "closed": False, "reverse": True},
              {"kind": "rounded_rectangle", "width": 6.0, "height": 3.0, "radius": 1.2, "center": [1.0, 2.0]},
              {"kind": "sine", "amplitude": 0.8, "periods": 1.5},
              {"kind": "s_curve", "radius": 2.5, "reverse": True},
              {"kind": "circle"}, {"kind": "line"}, {"kind": "ellipse"}):
        sc = from_dict({"path": d})
        f = tmp_path / "s.toml"
        f.write_text(sc.to_toml())
        back = load_scenario(str(f))
        assert back.path == sc.path
        assert build_path(sc.path.to_dict()) == sc.path


def test_scenario_errors_name_the_field_and_keep_the_old_path():
    sc = from_dict({"path": {"kind": "points", "points": BLOB, "closed": True}})
    with pytest.raises(ScenarioError, match=r"path\.points.*crosses itself"):
        sc.with_overrides({"path.points": [[0, 0], [2, 2], [2, 0], [0, 2]]})
    with pytest.raises(ScenarioError, match=r"path\.points"):
        sc.with_overrides({"path.points": [[0, 0], [1, 1]]})
    with pytest.raises(ScenarioError, match=r"path\.closed"):
        sc.with_overrides({"path.closed": 1})
    with pytest.raises(ScenarioError, match=r"path\.radius"):
        from_dict({"path": {"kind": "rounded_rectangle", "radius": 3.0}})
    with pytest.raises(ScenarioError, match=r"path\.bogus"):
        from_dict({"path": {"kind": "sine", "bogus": 1}})
    assert sc.path == PointsPath(BLOB, True)


def test_presets_are_smooth_enough_for_the_snake():
    for p in (rounded_rectangle(), sine(), s_curve()):
        assert p.min_radius_of_curvature > 0.8 * MIN_TURN_RADIUS
        assert p.kind == KIND_SPLINE
    rr = rounded_rectangle(width=5.0, height=4.0, radius=1.0)
    assert rr.length == pytest.approx(2 * 3 + 2 * 2 + 2 * math.pi * 1.0, rel=2e-3)
    sc = s_curve(radius=2.0, turn=math.pi / 2, lead=2.0)
    assert sc.length == pytest.approx(4 + math.pi * 2, rel=2e-3)


def test_hint_of_another_path_or_garbage_is_ignored():
    """The loop may hand the kernel a hint written for another path (or corrupted): never an
    out-of-range read, always the true closest point."""
    a, b = PointsPath(BLOB, True), sine()
    rev = a.reversed()
    out, ref = np.zeros(6), np.zeros(6)
    rng = np.random.default_rng(5)
    for q in rng.uniform(-4, 4, (100, 2)):
        for src in (a, b, rev):
            hint = np.zeros(HINT_SIZE)
            path_eval(KIND_SPLINE, src.data(), hint, q[0] + 0.01, q[1], out)
            for dst in (a, b, rev):
                if dst is src:
                    continue
                h2 = hint.copy()
                path_eval(KIND_SPLINE, dst.data(), h2, q[0], q[1], out)
                path_eval(KIND_SPLINE, dst.data(), np.zeros(HINT_SIZE), q[0], q[1], ref)
                np.testing.assert_allclose(out, ref, atol=1e-12)
        for garbage in (np.full(HINT_SIZE, np.nan), np.full(HINT_SIZE, 1e9), rng.normal(0, 100, HINT_SIZE)):
            path_eval(KIND_SPLINE, a.data(), garbage, q[0], q[1], out)
            path_eval(KIND_SPLINE, a.data(), np.zeros(HINT_SIZE), q[0], q[1], ref)
            np.testing.assert_allclose(out, ref, atol=1e-12)


def test_hessian_across_the_seam_of_a_closed_curve():
    """Regression (found by hypothesis): a foot point at the seam of a closed curve was clamped to
    the first segment's start instead of moving onto the last segment, freezing the normal."""
    path = PointsPath(points=((3.0, 0.0), (0.9270509831248424, 1.902113032590307),
                              (-2.427050983124842, 1.1755705045849465), (-2.427050983124843, -1.175570504584946),
                              (1.3619714992186398, -1.782013048376736)), closed=True)
    p = np.array([3.15328802e+00, -1.35131692e-03])
    _, _, H = path.eval(p)
    e = 1e-6
    fdH = np.array([(path.eval(p + e * u)[1] - path.eval(p - e * u)[1]) / (2 * e) for u in np.eye(2)])
    np.testing.assert_allclose(H, fdH.T, atol=1e-6)

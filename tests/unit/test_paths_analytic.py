"""The closed-form paths: kernel = readable eval, derivatives = finite differences, distances."""
import numpy as np
import pytest

from snakevhc.control.paths import HINT_SIZE, Circle, Ellipse, Line, path_eval

PATHS = [Circle(radius=1.5, center=(0.3, -0.2)), Line(point=(1.0, 2.0), heading=0.7),
         Ellipse(a=3.0, b=2.0, center=(0.5, -1.0), angle=0.4)]
PATHS += [p.reversed() for p in PATHS]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: repr(p))
def test_kernel_matches_eval_and_finite_differences(path):
    rng = np.random.default_rng(1)
    out = np.zeros(6)
    for p in rng.normal(size=(20, 2)) * 2:
        path_eval(path.kind, path.data(), np.zeros(HINT_SIZE), p[0], p[1], out)
        h, g, H = path.eval(p)
        np.testing.assert_allclose(out, [h, g[0], g[1], H[0, 0], H[0, 1], H[1, 1]], rtol=1e-12, atol=1e-12)
        eps = 1e-6
        for k in range(2):
            dp = np.zeros(2)
            dp[k] = eps
            hp, gp, _ = path.eval(p + dp)
            hm, gm, _ = path.eval(p - dp)
            assert (hp - hm) / (2 * eps) == pytest.approx(g[k], rel=1e-6, abs=1e-6)
            np.testing.assert_allclose((gp - gm) / (2 * eps), H[:, k], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("path", PATHS, ids=lambda p: repr(p))
def test_samples_lie_on_the_curve_in_the_direction_of_travel(path):
    S = path.sample(200)
    assert np.max(np.abs([path.eval(q)[0] for q in S])) < 1e-9
    assert np.max(path.distance(S)) < 1e-7
    # travel direction of (61) on the curve: [[0, 1], [-1, 0]] grad h
    for q0, q1 in zip(S[:-1:20], S[1::20]):
        g = path.eval(q0)[1]
        assert (q1 - q0) @ np.array([g[1], -g[0]]) > 0


def test_distances():
    c = Circle(radius=2.0)
    np.testing.assert_allclose(c.distance(np.array([[3.0, 0.0], [0.0, 0.5]])), [1.0, 1.5])
    line = Line(point=(0, 1), heading=0.0)
    np.testing.assert_allclose(line.distance(np.array([[5.0, 3.0], [-2.0, -1.0]])), [2.0, 2.0])
    e = Ellipse(a=3.0, b=2.0)
    np.testing.assert_allclose(e.distance(np.array([[4.0, 0.0], [0.0, 0.0], [0.0, -5.0]])), [1.0, 2.0, 3.0],
                               atol=1e-9)


def test_bad_parameters():
    with pytest.raises(ValueError, match="radius"):
        Circle(radius=-1)
    with pytest.raises(ValueError, match="path.b"):
        Ellipse(b=0)


def test_reversed_circle_is_followed_counter_clockwise():
    from snakevhc.app.runtime.simulation import simulate
    from snakevhc.app.scenario import load_scenario
    res = simulate(load_scenario("paper-circle", ["path.direction=-1", "duration=150", "window_start=100"]))
    assert res.ok and res.metrics.rms_dist < 0.05
    px, py = res.column("px"), res.column("py")
    ang = np.unwrap(np.arctan2(py, px))
    w = res.column("t") > 100
    assert ang[w][-1] - ang[w][0] > 0.5  # counter-clockwise

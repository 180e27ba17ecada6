"""Closed-loop behaviour the paper claims, on the full model, and the acceptance figures."""
import numpy as np
import pytest

from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation, simulate
from snakevhc.app.scenario import load_scenario


@pytest.fixture(scope="module")
def circle():
    return simulate(load_scenario("paper-circle"))


def test_paper_circle_reproduces_table3_test0(circle):
    m = circle.metrics
    assert circle.ok
    assert m.P2 == pytest.approx(47.29, rel=0.02)
    assert m.P3 == pytest.approx(2.775, rel=0.05)
    assert m.P1 == pytest.approx(0.1, rel=0.05)
    assert m.P4 == pytest.approx(0.2887, rel=0.10)
    assert m.window_s == (300.0, pytest.approx(600.0, abs=2e-3))


def test_vhc_constraint_error_decays_exponentially(circle):
    """Stage 1: the shape error of (13) obeys e'' + K_D e' + K_P e = 0 (poles -1.13, -8.87)."""
    e = circle.column("shape_err")
    e0 = e[0]
    assert e0 > 0.5
    for ts in (2.0, 4.0, 6.0):
        k = int(ts / 1e-3)
        assert e[k] < 2.5 * e0 * np.exp(-1.12 * ts)
    # what remains is the sampled-data residual of holding u over each 1 ms period
    assert np.max(e[int(20 / 1e-3):]) < 2e-3 * e0


def test_circle_settles_and_compensators_stay_bounded(circle):
    h = circle.column("h")
    t = circle.column("t")
    assert np.all(np.abs(h[t > circle.metrics.P2]) <= abs(h[0]) / 3)
    late = t > 100
    for name, bound in (("phi0", 0.5), ("phi0_dot", 1.0), ("lam_dot", 3.0)):
        v = circle.column(name)
        assert np.all(np.isfinite(v))
        assert np.max(np.abs(v[late])) < bound, name
    # steady state: the compensators neither grow nor drift between the two halves of the window
    w1, w2 = (t > 300) & (t < 450), t >= 450
    for name in ("phi0", "lam_dot"):
        v = circle.column(name)
        assert np.max(np.abs(v[w2])) < 1.2 * np.max(np.abs(v[w1])) + 1e-3


def test_paper_line_pd_reproduces_table4():
    res = simulate(load_scenario("paper-line-pd"))
    assert res.ok
    assert res.metrics.P2 == pytest.approx(58.37, rel=0.03)
    assert res.metrics.P1 == pytest.approx(0.0015, rel=0.15)


def test_halving_the_step_changes_the_metrics_by_less_than_1e6(circle):
    fine = simulate(load_scenario("paper-circle", ["substeps=2"]))
    for k in ("P1", "P2", "P3", "P4"):
        a, b = getattr(circle.metrics, k), getattr(fine.metrics, k)
        assert abs(a - b) <= 1e-6 * abs(a), (k, a, b)


def test_same_seed_is_bit_identical_and_chunking_does_not_matter():
    ov = ["duration=5", "window_start=0", "noise.sigma_theta=0.07", "noise.sigma_p=0.05", "noise.hold=0.003",
          "seed=42"]
    a = simulate(load_scenario("paper-circle", ov))
    b = simulate(load_scenario("paper-circle", ov))
    assert np.array_equal(a.records, b.records)
    sim = Simulation(load_scenario("paper-circle", ov))
    parts = [sim.advance(n) for n in (1, 999, 1234, 2766)]
    assert np.array_equal(np.vstack(parts), a.records)
    c = simulate(load_scenario("paper-circle", ov[:-1] + ["seed=43"]))
    assert not np.array_equal(a.records, c.records)


def test_noise_hold_keeps_each_sample_and_groups_are_independent():
    from snakevhc.sim.noise import NoiseSource
    src = NoiseSource(1, 3, {"theta": 1.0, "phi": 0.5}, {"theta": 4, "phi": 1})
    blk = np.vstack([src.block(0, 3), src.block(3, 7)])
    for i in range(0, 8, 4):
        assert np.all(blk[i:i + 4, :3] == blk[i, :3])
    assert not np.array_equal(blk[0, :3], blk[4, :3])
    assert not np.array_equal(blk[0, 5:7], blk[1, 5:7])  # phi: a new sample every period
    assert not blk[:, 3:5].any()  # p: sigma 0
    other = NoiseSource(1, 3, {"theta": 1.0}, {"theta": 4}).block(0, 10)
    np.testing.assert_array_equal(other[:, :3], blk[:, :3])


def test_sensor_noise_reaches_the_controller():
    ov = ["duration=3", "window_start=0"]
    quiet = simulate(load_scenario("paper-circle", ov))
    noisy = simulate(load_scenario("paper-circle", ov + ["noise.sigma_phi=0.01", "noise.sigma_head_dot=0.01"]))
    assert noisy.ok and not np.array_equal(quiet.records, noisy.records)


def test_controller_model_mismatch_test3_still_converges():
    res = simulate(load_scenario("paper-circle", ["model.friction_scale=0.9", "duration=300", "window_start=200"]))
    assert res.ok and res.metrics.P2 < 60 and res.metrics.rms_dist < 0.05


def test_torque_limit_saturates_and_antiwindup_keeps_it_stable():
    res = simulate(load_scenario("paper-circle", ["robot.u_max=1.5", "vhc.u_max=1.5", "duration=150",
                                                  "window_start=100"]))
    assert res.ok
    assert res.metrics.P3 <= 1.5 + 1e-12
    assert res.column("saturated").any()
    assert res.metrics.rms_dist < 0.1


def test_head_joint_offset_as_printed_diverges_and_says_why():
    """The errata: phi0 on the head joint only cannot turn tightly enough for R = 2 m."""
    res = simulate(load_scenario("paper-circle", ["vhc.phi0=head"]))
    assert not res.ok
    assert "compensator ran away" in res.message and res.t_stop < 600
    assert np.all(np.isfinite(res.records))


def test_coulomb_friction_plant_moves_with_stiffer_shape_gains():
    """The controller believes in viscous friction; against Coulomb friction of 0.1/0.6 m g the
    paper's K_P = K_D = 10 cannot hold the gait, K_P = 400, K_D = 40 can, and the snake advances."""
    res = simulate(load_scenario("paper-circle", ["robot.friction=coulomb", "gains.K_P=400", "gains.K_D=40",
                                                  "duration=40", "window_start=0"]))
    assert res.ok
    p = res.records[:, [REC["px"], REC["py"]]]
    assert np.linalg.norm(p[-1] - p[0]) > 0.5
    assert np.max(res.column("shape_err")[-5000:]) < 0.5

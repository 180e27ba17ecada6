"""The dashboard's linear analysis: poles of the paper's loops, and the sampled-data check
predicts what the full nonlinear simulation does."""
import math

import numpy as np
import pytest

from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.scenario import load_scenario
from snakevhc.control.analysis import analyse, gamma6, integrator_loop


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-circle")


def test_paper_gains_give_the_textbook_poles(sc):
    an = analyse(sc)
    assert an.ok and an.problems() == []
    loops = {lp.name.split(" (")[0]: lp for lp in an.loops}
    # s^2 + 10 s + 10: -5 +- sqrt(15)
    assert np.allclose(sorted(np.real(loops["body shape"].poles)), [-5 - math.sqrt(15), -5 + math.sqrt(15)])
    # 0.1 s^2 + s + 10: -5 +- 8.66j, zeta = 0.5
    assert np.allclose(loops["head angle"].poles, [-5 - 5 * math.sqrt(3) * 1j, -5 + 5 * math.sqrt(3) * 1j])
    assert min(loops["head angle"].zeta) == pytest.approx(0.5)
    # s^2 + s + 1: settling about 8 s (2 %)
    assert loops["phi0 compensator"].settling_time == pytest.approx(8.08, rel=0.03)
    # speed loop: -K_z and -K_lam gamma6
    sp = sorted(np.real(loops["speed"].poles))
    assert sp[0] == pytest.approx(-50.0)
    assert sp[1] == pytest.approx(-50.0 * an.gamma6)
    assert np.real(loops["path"].poles[0]) == pytest.approx(-0.6)
    for lp in an.loops:  # sampled poles agree with exp(sT) to first order in |s| T
        for s_T in np.array(lp.poles) * sc.control_period:
            assert min(abs(z - np.exp(s_T)) for z in lp.z_poles) <= abs(s_T) ** 2


def test_gamma6_is_positive_thrust_and_grows_with_anisotropy(sc):
    g, gmin = gamma6(sc.vhc)
    assert g > 0.0 and gmin <= g
    iso = sc.with_overrides({"model.c_t": 3.0, "model.c_n": 3.0})
    assert abs(gamma6(iso.vhc)[0]) < 1e-9 * max(1.0, g)  # no anisotropy, no thrust from undulation


def test_zoh_double_integrator_limit():
    # e'' = a, a = -K_D e' (K_P tiny): sampled stable iff K_D T < 2
    T = 1e-3
    assert integrator_loop("x", "", "", [[0, 1], [0, 0]], [0, 1], [1e-3, 1900.0], T).stable_sampled
    assert not integrator_loop("x", "", "", [[0, 1], [0, 0]], [0, 1], [1e-3, 2100.0], T).stable_sampled


@pytest.mark.parametrize("override,loop", [({"gains.eps": 4e-4}, "head angle"), ({"gains.K_D": 2500.0}, "body shape")])
def test_flagged_choice_diverges_and_safe_neighbour_does_not(sc, override, loop):
    bad = sc.with_overrides(override)
    an = analyse(bad)
    assert not an.ok and any(p.startswith(loop) for p in an.problems())
    sim = Simulation(bad)
    sim.advance(3000)
    assert sim.status != 0  # the full nonlinear loop runs away within 3 s
    key, val = next(iter(override.items()))
    safe = sc.with_overrides({key: val * 2.5 if key == "gains.eps" else val * 0.6})
    assert analyse(safe).ok
    sim = Simulation(safe)
    sim.advance(3000)
    assert sim.status == 0

"""The shadow run predicts exactly what the loop does when the proposed change is applied."""
import pytest

from snakevhc.app.record.shadow import shadow_run
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.scenario import ScenarioError, load_scenario


def _live():
    sc = load_scenario("paper-circle", ["noise.sigma_theta=0.02", "noise.sigma_p=0.003"])
    sim = Simulation(sc)
    sim.advance(1500)
    return sim


def test_a_fork_continues_exactly_like_the_original_and_leaves_it_untouched():
    sim = _live()
    x0 = sim.x.copy()
    f = sim.fork()
    a = f.advance(2000)
    assert sim.x.tobytes() == x0.tobytes() and sim.k == 1500  # the live run did not move
    b = sim.advance(2000)
    assert a.tobytes() == b.tobytes() and f.x.tobytes() == sim.x.tobytes()


def test_shadow_of_a_gain_change_is_the_run_that_then_applies_it():
    sim = _live()
    change = {"gains.K_tran": 1.0, "noise.sigma_theta": 0.01}
    pred = shadow_run(sim, change, horizon_s=2.0)
    assert pred.ok and len(pred.records) == 2000 and pred.t0 == sim.t
    sim.update(sim.scenario.with_overrides(change))
    assert pred.records.tobytes() == sim.advance(2000).tobytes()
    assert pred.metrics is not None and pred.metrics.P1 >= 0


def test_bad_proposals_are_refused_with_the_key_named():
    sim = _live()
    with pytest.raises(ScenarioError, match="gains.K_P"):
        shadow_run(sim, {"gains.K_P": -1.0}, 1.0)
    with pytest.raises(ValueError, match="robot.N"):
        shadow_run(sim, {"robot.N": 12}, 1.0)
    with pytest.raises(ValueError, match="horizon_s"):
        shadow_run(sim, None, 0.0)

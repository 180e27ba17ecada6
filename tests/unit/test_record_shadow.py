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


def test_the_shadow_reply_carries_the_predicted_rows_on_the_history_periods_and_refuses_bad_requests():
    import math

    from snakevhc.app.link import wire
    from snakevhc.app.record.shadow import MAX_ROWS, shadow_reply
    sim = _live()
    k0, t0 = sim.k, sim.t
    r = shadow_reply(sim.fork(), {"set": {"gains.K_tran": 1.0}, "horizon_s": 3.0}, k0, every=10)
    assert r["ok"] and r["k0"] == k0 and r["t0"] == t0 and r["fields"] == ["t", *wire.TELEMETRY_FIELDS]
    assert 0 < len(r["rows"]) <= MAX_ROWS and set(r["metrics"]) == {"P1", "P2", "P3", "P4"}
    i_t, i_h = 0, r["fields"].index("h_true")
    sim.update(sim.scenario.with_overrides({"gains.K_tran": 1.0}))
    rec = sim.advance(3000)
    from snakevhc.app.runtime.fields import REC
    live = {round(float(t), 9): h for t, h in zip(rec[:, REC["t"]], rec[:, REC["h_true"]])}
    for row in r["rows"][:50]:  # the applied run passes through every predicted row, exactly
        assert live[round(row[i_t], 9)] == row[i_h]
    long = shadow_reply(sim.fork(), {"horizon_s": 60.0}, sim.k, every=10)
    assert len(long["rows"]) <= MAX_ROWS and all(math.isfinite(x[0]) for x in long["rows"])
    for bad, key in (({"horizon_s": -1}, "horizon_s"), ({"horizon_s": True}, "horizon_s"), ({"set": [1]}, "set"),
                     ({"set": {"gains.K_P": -1.0}}, "gains.K_P")):
        out = shadow_reply(sim.fork(), bad, sim.k)
        assert not out["ok"] and key in out["error"]

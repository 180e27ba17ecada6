"""A recording of a running Simulation from where it is (app.record.live), driven as the local loop drives it."""
import pytest

from snakevhc.app.record.live import LiveRecording, new_path
from snakevhc.app.record.reader import iter_messages, open_recording
from snakevhc.app.record.resim import resimulate
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.runtime.status import STATUS_OK
from snakevhc.app.scenario import load_scenario


def run(sim, rec, n, estop=False):
    k0 = sim.k
    r, ys, us = sim.advance_captured(n, estop=estop)
    rec.periods(k0, r, ys, us, estop)
    return len(r)


def change(sim, rec, changes):
    sim.update(sim.scenario.with_overrides(changes))
    rec.params(changes)


def test_a_mid_run_recording_through_a_divergence_and_a_reset_resimulates_bit_for_bit(tmp_path):
    sim = Simulation(load_scenario("paper-circle", ["noise.sigma_theta=0.01", "noise.hold=0.003"]))
    sim.advance(1501)
    sim.update(sim.scenario.with_overrides({"noise.sigma_p": 0.002}))  # noise streams remade mid-run
    sim.advance(250)
    path = new_path(str(tmp_path), "sim")
    rec = LiveRecording(sim, "sim", path, background=False)
    done = run(sim, rec, 300)
    change(sim, rec, {"gains.K_tran": 1.0})
    done += run(sim, rec, 200)
    rec.event("estop", {})
    done += run(sim, rec, 50, estop=True)
    change(sim, rec, {"limits.lam_dot_max": 1e-9})  # a runaway bound the run leaves at once
    ran = run(sim, rec, 200, estop=True)
    assert sim.status != STATUS_OK and ran < 200
    done += ran
    head = rec.where()
    sim.reset(sim.scenario.with_overrides({"limits.lam_dot_max": 50.0}))
    rec.event("reset", {"set": {"limits.lam_dot_max": 50.0}, "paused": False}, head)
    done += run(sim, rec, 400)
    st = rec.close()
    assert st["periods"] == done and st["resets"] == 1
    r = open_recording(path)
    assert r.count("telemetry") == r.count("state") == r.count("cmd") == done
    start = next(iter_messages(path, "start"))
    assert start["k"] == 1751 and start["noise_start"] == 1501
    k = [m["k"] for m in iter_messages(path, "telemetry")]
    assert k[:done - 400] == list(range(1751, 1751 + done - 400)) and k[done - 400:] == list(range(400))
    rep = resimulate(path)
    assert rep.ok, rep.message
    assert rep.periods == done


def test_a_changed_start_state_is_found_by_resim(tmp_path):
    sim = Simulation(load_scenario("paper-circle"))
    sim.advance(100)
    path = new_path(str(tmp_path), "sim")
    rec = LiveRecording(sim, "sim", path, background=False)
    sim.x[0] += 1e-12  # the state moves after its snapshot was written: the file no longer follows from it
    run(sim, rec, 50)
    rec.close()
    rep = resimulate(path)
    assert not rep.ok and rep.difference["channel"] in ("state", "telemetry", "cmd")


def test_new_names_never_overwrite(tmp_path):
    a = new_path(str(tmp_path), "r1", now=0.0)
    b = new_path(str(tmp_path), "r1", now=0.0)
    assert a != b and a.endswith("snakevhc-r1-19700101-000000.mcap") and b.endswith("-2.mcap")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OSError):  # a file where the folder should be: an error, not a crash later
        new_path(str(tmp_path / "file"), "r1")

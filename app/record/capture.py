"""The compiled loop with every period's measurement and applied torques kept.

``run_periods`` (the engine) returns only the record fields; a recording also needs the
measurement y (state channel) and the applied torques (cmd channel) of each period. This
kernel drives ``run_periods`` one period at a time inside compiled code and copies its
y and ua buffers out, so the physics is exactly the engine's (bit for bit). An e-stop is a
zero torque limit (u_max = 0 in the packed robot parameters): saturation then applies zero
torque while the compensators keep running.
"""
from __future__ import annotations

import numpy as np

from snakevhc.app.runtime.engine import REC_SIZE, STATUS_OK, run_periods
from snakevhc.sim.jit import njit

U_MAX = 11  # index of u_max in RobotParams.pack()


@njit()
def run_periods_captured(rp, x, ctrl_kind, cp, pp, cs, kind, pdata, hint, hint_true, T, n_sub, k0, n, noise,
                         limits, rec, ys, us, ws_plant, ws_ctrl, y, th, thd, p, pd, u, ua, tele, hv):
    """run_periods, one period at a time, copying y into ys[j] and the applied torques into us[j]."""
    for j in range(n):
        status, done = run_periods(rp, x, ctrl_kind, cp, pp, cs, kind, pdata, hint, hint_true, T, n_sub, k0 + j, 1,
                                   noise[j:j + 1], limits, rec[j:j + 1], ws_plant, ws_ctrl, y, th, thd, p, pd, u,
                                   ua, tele, hv)
        ys[j, :] = y
        us[j, :] = ua
        if status != 0:
            return status, j + 1
    return 0, n


def advance_captured(sim, n: int, estop: bool = False):
    """Advance a Simulation by n periods; (records, measurements y, applied torques) of each.

    Mirrors ``Simulation.advance`` (same state, noise stream, status handling).
    """
    N = sim.N
    if sim.status != STATUS_OK or n <= 0:
        return np.zeros((0, REC_SIZE)), np.zeros((0, 2 * N + 4)), np.zeros((0, N - 1))
    sc = sim.scenario
    rec = np.empty((n, REC_SIZE))
    ys = np.empty((n, 2 * N + 4))
    us = np.empty((n, N - 1))
    rp = sim.rp
    if estop:
        rp = rp.copy()
        rp[U_MAX] = 0.0
    noise = sim.noise.block(sim.k, n)
    status, done = run_periods_captured(rp, sim.x, sim.ctrl_kind, sim.cp, sim.pp, sim.cs, sim.path.kind, sim.pdata,
                                        sim.hint, sim.hint_true, sc.control_period, sc.substeps, sim.k, n, noise,
                                        sim.limits, rec, ys, us, **sim.buf)
    done = int(done)
    sim.k += done
    sim.status = int(status)
    if done:
        sim.last_record = rec[done - 1].copy()
    return rec[:done], ys[:done], us[:done]

"""The compiled sampled-data loop: sensors -> controller -> actuators -> plant, per period.

Every loop of the project (headless run, Zenoh plant, dashboard) advances the plant
with the same kernels; this one runs many periods without returning to Python.
"""
from __future__ import annotations

import math

import numpy as np
from snakevhc.sim.jit import njit

from snakevhc.control.layout import (
    CS_LAM, CS_LAMDOT, CS_PHI0, CS_PHI0DOT, T_END, T_SAT, T_SHAPE, T_THERR, T_THREF, T_ULAM, T_UPHI0,
    T_VREF, T_VT, TELE_SIZE,
)
from snakevhc.control.paths.kernel import path_eval
from snakevhc.control.pd import pd_step
from snakevhc.control.vhc import vhc_step
from snakevhc.sim.kernels import rk4_period, saturate
from snakevhc.sim.sensors import measure, reconstruct

REC_NAMES = ("t", "h", "u_norm", "u_absmax", "px", "py", "theta_N", "v_t", "v_ref", "theta_ref",
             "theta_N_err", "phi0", "lam", "lam_dot", "phi0_dot", "shape_err", "u_lam", "u_phi0",
             "saturated", "end_passed")
REC = {n: i for i, n in enumerate(REC_NAMES)}
REC_SIZE = len(REC_NAMES)

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_LAMDOT = 2
STATUS_PHI0 = 3
STATUS_TEXT = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "the plant state became non-finite",
    STATUS_LAMDOT: "the speed compensator ran away (|lam_dot| above its limit)",
    STATUS_PHI0: "the head-angle compensator ran away (|phi0| above its limit)",
}


def engine_buffers(N: int) -> dict:
    """Scratch arrays for :func:`run_periods` (allocated once per loop)."""
    return dict(
        ws_plant=np.zeros(20 * N + 5 * (2 * N + 4) + 16),
        ws_ctrl=np.zeros(24 * N + 16),
        y=np.zeros(2 * N + 4),
        th=np.zeros(N), thd=np.zeros(N), p=np.zeros(2), pd=np.zeros(2),
        u=np.zeros(N - 1), ua=np.zeros(N - 1), tele=np.zeros(TELE_SIZE), hv=np.zeros(6),
    )


@njit()
def run_periods(rp, x, ctrl_kind, cp, pp, cs, kind, pdata, hint, hint_true, T, n_sub, k0, n,
                noise, limits, rec, ws_plant, ws_ctrl, y, th, thd, p, pd, u, ua, tele, hv):
    """Run n control periods from period index k0; returns (status, periods done).

    noise (n, 3N + 6): per-period noise rows [n_theta, n_p, n_y] (app.noise): configuration
    noise through the sensors, then additive noise on each reading.
    limits = [lam_dot_max, phi0_max]. rec (n, REC_SIZE) receives one row per period
    (true h and applied torques).
    """
    N = x.shape[0] // 2 - 2
    l_ctrl = cp[2]
    u_max = rp[11]
    for k in range(n):
        t = (k0 + k) * T
        measure(N, rp[2], x, noise[k, 0:N], noise[k, N:N + 2], y)
        for i in range(2 * N + 4):
            y[i] += noise[k, N + 2 + i]
        reconstruct(N, l_ctrl, y, th, thd, p, pd)
        if ctrl_kind == 0:
            vhc_step(cp, th, thd, p, pd, cs, kind, pdata, hint, T, u, tele, ws_ctrl)
        else:
            cs[2] = pd_step(pp, th, thd, p, pd, t, kind, pdata, hint, u, tele, hv)
            cs[0] = pp[6] * t
            cs[1] = pp[6]
        saturate(u, u_max, ua)
        unorm = 0.0
        umax_abs = 0.0
        for i in range(N - 1):
            unorm += ua[i] * ua[i]
            umax_abs = max(umax_abs, abs(ua[i]))
        path_eval(kind, pdata, hint_true, x[N], x[N + 1], hv)
        r = rec[k]
        r[0] = t
        r[1] = hv[0]
        r[2] = math.sqrt(unorm)
        r[3] = umax_abs
        r[4] = x[N]
        r[5] = x[N + 1]
        r[6] = x[N - 1]
        r[7] = tele[T_VT]
        r[8] = tele[T_VREF]
        r[9] = tele[T_THREF]
        r[10] = tele[T_THERR]
        r[11] = cs[CS_PHI0]
        r[12] = cs[CS_LAM]
        r[13] = cs[CS_LAMDOT]
        r[14] = cs[CS_PHI0DOT]
        r[15] = tele[T_SHAPE]
        r[16] = tele[T_ULAM]
        r[17] = tele[T_UPHI0]
        r[18] = tele[T_SAT]
        r[19] = tele[T_END]
        rk4_period(rp, x, ua, T, n_sub, ws_plant)
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                return 1, k + 1
        if abs(cs[CS_LAMDOT]) > limits[0] or not math.isfinite(cs[CS_LAMDOT]):
            return 2, k + 1
        if abs(cs[CS_PHI0]) > limits[1] or not math.isfinite(cs[CS_PHI0]):
            return 3, k + 1
    return 0, n

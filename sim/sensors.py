"""What a real robot measures, and Remark 9.3's reconstruction of theta and p from it.

A measurement is [phi (N-1), theta_N, x_N, y_N, phi_dot (N-1), theta_N_dot, x_N_dot,
y_N_dot]: encoder joint angles, the head link's angle and centre position (camera), and
their rates. Noise is specified where the paper puts it (Tests 1-2): an additive n_theta
on every link angle and n_p on the CM position. The sensors report the phi, theta_N and
head position of that perturbed configuration, so reconstruction returns theta + n_theta
and p + n_p exactly. Rates are noise-free.
"""
from __future__ import annotations

import math

import numpy as np

from snakevhc.sim.jit import njit


def measurement_size(N: int) -> int:
    """Length of a measurement vector."""
    return 2 * N + 4


@njit()
def measure(N, l, x, n_theta, n_p, y):
    """Sensor readings y of the plant state x with configuration-space noise (n_theta, n_p)."""
    # perturbed configuration
    thN = x[N - 1] + n_theta[N - 1]
    sx = 0.0
    sy = 0.0
    sdx = 0.0
    sdy = 0.0
    # head position minus CM: (l/N) e^T H A cos(theta) = (l/N) sum_j (j+1) (c_j + c_{j+1})
    for j in range(N - 1):
        a0 = x[j] + n_theta[j]
        a1 = x[j + 1] + n_theta[j + 1]
        y[j] = a0 - a1
        y[N + 2 + j] = x[N + 2 + j] - x[N + 3 + j]
        wgt = (j + 1) * l / N
        sx += wgt * (math.cos(a0) + math.cos(a1))
        sy += wgt * (math.sin(a0) + math.sin(a1))
        sdx -= wgt * (math.sin(a0) * x[N + 2 + j] + math.sin(a1) * x[N + 3 + j])
        sdy += wgt * (math.cos(a0) * x[N + 2 + j] + math.cos(a1) * x[N + 3 + j])
    y[N - 1] = thN
    y[N] = x[N] + n_p[0] + sx
    y[N + 1] = x[N + 1] + n_p[1] + sy
    y[2 * N + 1] = x[2 * N + 1]
    y[2 * N + 2] = x[2 * N + 2] + sdx
    y[2 * N + 3] = x[2 * N + 3] + sdy


@njit()
def reconstruct(N, l, y, th, thd, p, pdot):
    """Remark 9.3: theta = H phi + e theta_N, p = (x_N, y_N) - (l/N) [e^T H A cos; e^T H A sin](theta), and rates."""
    th[N - 1] = y[N - 1]
    thd[N - 1] = y[2 * N + 1]
    for j in range(N - 2, -1, -1):
        th[j] = th[j + 1] + y[j]
        thd[j] = thd[j + 1] + y[N + 2 + j]
    sx = 0.0
    sy = 0.0
    sdx = 0.0
    sdy = 0.0
    for j in range(N - 1):
        wgt = (j + 1) * l / N
        c0 = math.cos(th[j])
        c1 = math.cos(th[j + 1])
        s0 = math.sin(th[j])
        s1 = math.sin(th[j + 1])
        sx += wgt * (c0 + c1)
        sy += wgt * (s0 + s1)
        sdx -= wgt * (s0 * thd[j] + s1 * thd[j + 1])
        sdy += wgt * (c0 * thd[j] + c1 * thd[j + 1])
    p[0] = y[N] - sx
    p[1] = y[N + 1] - sy
    pdot[0] = y[2 * N + 2] - sdx
    pdot[1] = y[2 * N + 3] - sdy


def measure_np(N, l, x, n_theta=None, n_p=None):
    """Convenience wrapper returning a new measurement vector."""
    y = np.zeros(measurement_size(N))
    measure(N, l, np.asarray(x, float), np.zeros(N) if n_theta is None else np.asarray(n_theta, float),
            np.zeros(2) if n_p is None else np.asarray(n_p, float), y)
    return y


def reconstruct_np(N, l, y):
    """Convenience wrapper returning theta, theta_dot, p, p_dot."""
    th, thd, p, pdot = np.zeros(N), np.zeros(N), np.zeros(2), np.zeros(2)
    reconstruct(N, l, np.asarray(y, float), th, thd, p, pdot)
    return th, thd, p, pdot

"""Plant state layout x = [theta (N), p (2), theta_dot (N), p_dot (2)] and kinematics."""
from __future__ import annotations

import numpy as np


def split_state(x, N):
    """Views theta, p, theta_dot, p_dot of a state vector."""
    return x[:N], x[N:N + 2], x[N + 2:2 * N + 2], x[2 * N + 2:2 * N + 4]


def initial_state(N, theta=0.0, p=(-4.0, 1.0), theta_dot=0.0, p_dot=(0.0, 0.0)):
    """A state vector from link angles (scalar or N), CM position and their rates."""
    x = np.zeros(2 * N + 4)
    th, pp, thd, pdot = split_state(x, N)
    th[:] = theta
    pp[:] = p
    thd[:] = theta_dot
    pdot[:] = p_dot
    return x


def link_positions(theta, p, l):
    """Link centres X, Y (Liljebaeck: X = -l K^T cos(theta) + e p_x)."""
    c, s = np.cos(theta), np.sin(theta)
    # x_{i+1} = x_i + l (cos th_i + cos th_{i+1}); shift so the mean is p
    dx = np.concatenate([[0.0], np.cumsum(l * (c[:-1] + c[1:]))])
    dy = np.concatenate([[0.0], np.cumsum(l * (s[:-1] + s[1:]))])
    return dx - dx.mean() + p[0], dy - dy.mean() + p[1]


def link_velocities(theta, theta_dot, p_dot, l):
    """Link centre velocities X_dot, Y_dot (eq. 5: l K^T S theta_dot + e p_x_dot)."""
    c, s = np.cos(theta), np.sin(theta)
    wx = -l * s * theta_dot
    wy = l * c * theta_dot
    vx = np.concatenate([[0.0], np.cumsum(wx[:-1] + wx[1:])])
    vy = np.concatenate([[0.0], np.cumsum(wy[:-1] + wy[1:])])
    return vx - vx.mean() + p_dot[0], vy - vy.mean() + p_dot[1]


def link_ends(theta, p, l):
    """Tail and head ends (N, 2) each of every link."""
    X, Y = link_positions(theta, p, l)
    d = l * np.c_[np.cos(theta), np.sin(theta)]
    C = np.c_[X, Y]
    return C - d, C + d

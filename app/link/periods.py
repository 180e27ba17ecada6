"""A robot node's per-period log in preallocated arrays (no per-period Python objects), saved as .npz."""
from __future__ import annotations

import numpy as np


class PeriodRecord:
    """One row per period: wall time, robot time, state seq, flags, command epoch, tick lateness, torques."""

    def __init__(self, nu: int, cap: int = 65536):
        self.n = 0
        self.scal = np.zeros((cap, 6))   # wall, t, seq, flags, epoch, late
        self.u = np.zeros((cap, nu))

    def add(self, wall, t, seq, flags, u, epoch, late):
        if self.n == len(self.scal):
            self.scal = np.concatenate([self.scal, np.zeros_like(self.scal)])
            self.u = np.concatenate([self.u, np.zeros_like(self.u)])
        self.scal[self.n] = (wall, t, seq, flags, epoch, late)
        self.u[self.n] = u
        self.n += 1

    def save(self, path, **extra):
        s, u = self.scal[:self.n], self.u[:self.n]
        np.savez(path, wall=s[:, 0], t=s[:, 1], seq=s[:, 2].astype(np.int64), flags=s[:, 3].astype(np.int64),
                 cmd_epoch=s[:, 4].astype(np.int64), late=s[:, 5], u=u, u_norm=np.sqrt(np.sum(u * u, axis=1)),
                 **extra)

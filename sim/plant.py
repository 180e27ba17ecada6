"""The simulated robot alone: sensor readings out, torques in (sim side of the period)."""
from __future__ import annotations

import numpy as np

from snakevhc.sim.kernels import rk4_period, saturate, workspace
from snakevhc.sim.noise import noise_source
from snakevhc.sim.sensors import measure, measurement_size


class Plant:
    """The simulated robot alone: sensors out, torques in (the Zenoh plant node's core)."""

    def __init__(self, scenario: Scenario):
        sc = scenario
        self.scenario = sc
        self.N = sc.robot.N
        self.rp = sc.robot.pack()
        self.x, _ = sc.initial_arrays()
        self.k = 0
        self.noise = noise_source(sc)
        self.ws = workspace(self.N)
        self.y = np.zeros(measurement_size(self.N))
        self.ua = np.zeros(self.N - 1)

    @property
    def t(self) -> float:
        return self.k * self.scenario.control_period

    def measure(self) -> np.ndarray:
        """The sensor readings at the current period (see sim.sensors)."""
        n = self.noise.block(self.k, 1)[0]
        N = self.N
        measure(N, self.rp[2], self.x, n[:N], n[N:N + 2], self.y)
        return self.y + n[N + 2:]

    def apply(self, u) -> np.ndarray:
        """Saturate u and integrate one control period; returns the applied torques."""
        sc = self.scenario
        saturate(np.asarray(u, float), sc.robot.u_max, self.ua)
        rk4_period(self.rp, self.x, self.ua, sc.control_period, sc.substeps, self.ws)
        self.k += 1
        return self.ua.copy()

    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.x)))

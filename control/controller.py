"""The controller alone: measurements in, torques and telemetry out."""
from __future__ import annotations

import numpy as np

from snakevhc.control.layout import TELE_NAMES, TELE_SIZE
from snakevhc.control.paths import HINT_SIZE
from snakevhc.control.pd import pd_step
from snakevhc.control.vhc import controller_workspace, vhc_step
from snakevhc.sim.sensors import reconstruct

CTRL_VHC = 0
CTRL_PD = 1


class Controller:
    """The controller alone: measurements in, torques and telemetry out."""

    def __init__(self, scenario: Scenario):
        sc = scenario
        self.scenario = sc
        self.N = sc.robot.N
        _, self.cs = sc.initial_arrays()
        self.cp = sc.vhc.pack()
        self.pp = sc.pd.pack(self.N)
        self.kind = CTRL_VHC if sc.controller == "vhc" else CTRL_PD
        self.pdata = sc.path.data()
        self.hint = np.zeros(HINT_SIZE)
        self.ws = controller_workspace(self.N)
        self.th, self.thd = np.zeros(self.N), np.zeros(self.N)
        self.p, self.pd = np.zeros(2), np.zeros(2)
        self.u = np.zeros(self.N - 1)
        self.tele = np.zeros(TELE_SIZE)
        self.hv = np.zeros(6)

    def update(self, scenario: Scenario) -> None:
        """Swap in new gains, gait, path or model keeping the compensator state (like Simulation.update)."""
        old = self.scenario
        if scenario.robot.N != old.robot.N or scenario.control_period != old.control_period:
            raise ValueError("robot.N and control_period apply on restart only")
        self.scenario = scenario
        self.cp = scenario.vhc.pack()
        self.pp = scenario.pd.pack(self.N)
        self.kind = CTRL_VHC if scenario.controller == "vhc" else CTRL_PD
        if scenario.path != old.path:
            self.pdata = scenario.path.data()
            self.hint[:] = 0.0

    def step(self, y, t: float):
        """Torques u (N-1) and telemetry (dict) for measurement y taken at time t."""
        sc = self.scenario
        reconstruct(self.N, self.cp[2], np.asarray(y, float), self.th, self.thd, self.p, self.pd)
        if self.kind == CTRL_VHC:
            vhc_step(self.cp, self.th, self.thd, self.p, self.pd, self.cs, sc.path.kind, self.pdata,
                     self.hint, sc.control_period, self.u, self.tele, self.ws)
        else:
            self.cs[2] = pd_step(self.pp, self.th, self.thd, self.p, self.pd, t, sc.path.kind, self.pdata,
                                 self.hint, self.u, self.tele, self.hv)
            self.cs[0] = self.pp[6] * t
            self.cs[1] = self.pp[6]
        return self.u.copy(), self.telemetry()

    def telemetry(self) -> dict:
        d = {n: float(v) for n, v in zip(TELE_NAMES, self.tele)}
        d.update(lam=float(self.cs[0]), lam_dot=float(self.cs[1]), phi0=float(self.cs[2]),
                 phi0_dot=float(self.cs[3]))
        return d

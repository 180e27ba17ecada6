"""The simulation loop: plant and controller in one process, advanced by the compiled period.

``Simulation`` runs the compiled loop in chunks (headless runs, the dashboard's local
loop). ``sim.plant.Plant`` and ``control.controller.Controller`` are the same computation
split where a wire can go between them (Zenoh nodes): Plant.measure -> Controller.step ->
Plant.apply gives bit-identical results to ``Simulation``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from snakevhc.control.controller import CTRL_PD, CTRL_VHC
from snakevhc.app.runtime.engine import (
    REC, REC_SIZE, STATUS_OK, STATUS_TEXT, engine_buffers, run_periods,
)
from snakevhc.sim.noise import noise_source
from snakevhc.app.scenario import Scenario
from snakevhc.control.metrics import Metrics, compute_metrics
from snakevhc.control.paths import HINT_SIZE


def _limits(sc: Scenario):
    return np.array([sc.limits.lam_dot_max, sc.limits.phi0_max])


@dataclass
class RunResult:
    """A finished (or stopped) run: per-period records, status and metrics."""

    scenario: Scenario
    records: np.ndarray
    status: int
    t_stop: float
    wall_s: float
    metrics: Metrics | None

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def message(self) -> str:
        if self.ok:
            return "ok"
        return f"diverged at t = {self.t_stop:.3f} s: {STATUS_TEXT[self.status]}"

    def column(self, name: str) -> np.ndarray:
        return self.records[:, REC[name]]


class Simulation:
    """Plant and controller in one process, advanced by the compiled loop."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        sc = scenario
        self.N = sc.robot.N
        self.x, self.cs = sc.initial_arrays()
        self.k = 0
        self.rp = sc.robot.pack()
        self.cp = sc.vhc.pack()
        self.pp = sc.pd.pack(self.N)
        self.ctrl_kind = CTRL_VHC if sc.controller == "vhc" else CTRL_PD
        self.path = sc.path
        self.pdata = sc.path.data()
        self.hint = np.zeros(HINT_SIZE)
        self.hint_true = np.zeros(HINT_SIZE)
        self.noise = noise_source(sc)
        self.buf = engine_buffers(self.N)
        self.limits = _limits(sc)
        self.status = STATUS_OK
        self.last_record = np.zeros(REC_SIZE)

    @property
    def t(self) -> float:
        return self.k * self.scenario.control_period

    def update(self, scenario: Scenario) -> None:
        """Swap in new parameters (gains, gait, path, friction, noise, limits) keeping the state.

        The number of links and the control period cannot change mid-run: use ``reset``.
        """
        old = self.scenario
        if scenario.robot.N != old.robot.N or scenario.control_period != old.control_period:
            raise ValueError("robot.N and control_period apply on reset only")
        self.scenario = scenario
        self.rp = scenario.robot.pack()
        self.cp = scenario.vhc.pack()
        self.pp = scenario.pd.pack(self.N)
        self.ctrl_kind = CTRL_VHC if scenario.controller == "vhc" else CTRL_PD
        if scenario.path != old.path:
            self.path = scenario.path
            self.pdata = scenario.path.data()
            self.hint[:] = 0.0
            self.hint_true[:] = 0.0
        if scenario.noise != old.noise or scenario.seed != old.seed:
            # fresh streams, indexed so that they start at the current period
            self.noise = noise_source(scenario, start_period=self.k)
        self.limits = _limits(scenario)

    def reset(self, scenario: Scenario | None = None) -> None:
        """Back to t = 0 with the given (or current) scenario."""
        self.__init__(scenario or self.scenario)

    def advance(self, n: int) -> np.ndarray:
        """Run n periods; returns their records (fewer rows if the run stopped)."""
        if self.status != STATUS_OK:
            return np.zeros((0, REC_SIZE))
        sc = self.scenario
        rec = np.empty((n, REC_SIZE))
        noise = self.noise.block(self.k, n)
        status, done = run_periods(self.rp, self.x, self.ctrl_kind, self.cp, self.pp, self.cs,
                                   self.path.kind, self.pdata, self.hint, self.hint_true,
                                   sc.control_period, sc.substeps, self.k, n, noise, self.limits,
                                   rec, **self.buf)
        self.k += int(done)
        self.status = int(status)
        if done:
            self.last_record = rec[done - 1].copy()
        return rec[:done]

    def run(self, progress=None, chunk: int = 10000) -> RunResult:
        """Run to the scenario's duration (or divergence); ``progress(fraction)`` per chunk."""
        sc = self.scenario
        total = sc.n_periods - self.k
        out = np.empty((total, REC_SIZE))
        i = 0
        t0 = time.perf_counter()
        while i < total and self.status == STATUS_OK:
            n = min(chunk, total - i)
            r = self.advance(n)
            out[i:i + len(r)] = r
            i += len(r)
            if progress:
                progress(i / total)
        wall = time.perf_counter() - t0
        return finish(sc, out[:i], self.status, self.t, wall)


def finish(sc: Scenario, rec: np.ndarray, status: int, t_stop: float, wall: float) -> RunResult:
    """Wrap records in a RunResult with metrics (None if the run is empty)."""
    metrics = None
    if len(rec):
        P = rec[:, [REC["px"], REC["py"]]]
        dist = sc.path.distance(P)
        metrics = compute_metrics(rec[:, REC["t"]], rec[:, REC["h"]], rec[:, REC["u_norm"]],
                                  rec[:, REC["u_absmax"]], dist, sc.window_start)
    return RunResult(sc, rec, status, t_stop, wall, metrics)


def simulate(scenario: Scenario, progress=None) -> RunResult:
    """Run a scenario headless from t = 0."""
    return Simulation(scenario).run(progress=progress)


__all__ = ["Simulation", "RunResult", "simulate", "finish"]

"""The shadow run: what a proposed parameter change would do, simulated ahead from the live state.

``Simulation.fork()`` copies a running Simulation (plant and compensator state, path hints, the
noise streams where they are), so that advancing the copy is exactly what the original
would do next; ``shadow_run(sim, changes, horizon_s)`` applies the proposed changes to a
fork and runs the compiled loop ``horizon_s`` of robot time ahead. With no changes the
prediction is the live run itself, bit for bit. Against a real robot the fork starts from
the controller's model and the plant scenario: it is a model prediction, not the robot.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.control.metrics import Metrics, compute_metrics

DEFAULT_HORIZON_S = 60.0


@dataclass
class ShadowResult:
    """The prediction: per-period records from the fork point, its status, metrics and wall time."""

    records: np.ndarray
    status: int
    t0: float
    horizon_s: float
    wall_s: float
    metrics: Metrics | None

    @property
    def ok(self) -> bool:
        return self.status == 0


def shadow_run(sim: Simulation, changes: dict | None = None, horizon_s: float = DEFAULT_HORIZON_S) -> ShadowResult:
    """Run a fork of ``sim`` with ``changes`` (dotted scenario keys) applied, ``horizon_s`` ahead.

    P1-P4 of the prediction are over the second half of the horizon. ScenarioError (naming the
    key) for a bad change, ValueError for one that needs a reset (robot.N, control_period).
    """
    if not horizon_s > 0:
        raise ValueError(f"horizon_s must be > 0, got {horizon_s!r}")
    f = sim.fork()
    if changes:
        f.update(sim.scenario.with_overrides(changes))
    n = int(round(horizon_s / sim.scenario.control_period))
    t_start = f.t
    w0 = time.perf_counter()
    rec = f.advance(n)
    wall = time.perf_counter() - w0
    metrics = None
    if len(rec):
        P = rec[:, [REC["px"], REC["py"]]]
        metrics = compute_metrics(rec[:, REC["t"]], rec[:, REC["h_true"]], rec[:, REC["u_norm"]],
                                  rec[:, REC["u_absmax"]], f.scenario.path.distance(P), t_start + 0.5 * horizon_s)
    return ShadowResult(rec, f.status, t_start, horizon_s, wall, metrics)


__all__ = ["shadow_run", "ShadowResult", "DEFAULT_HORIZON_S"]

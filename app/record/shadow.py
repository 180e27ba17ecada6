"""The shadow run: what a proposed parameter change would do, simulated ahead from the live state.

``Simulation.fork()`` copies a running Simulation (plant and compensator state, path hints, the
noise streams where they are), so that advancing the copy is exactly what the original
would do next; ``shadow_run(sim, changes, horizon_s)`` applies the proposed changes to a
fork and runs the compiled loop ``horizon_s`` of robot time ahead. With no changes the
prediction is the live run itself, bit for bit. Against a real robot the fork starts from
the controller's model and the plant scenario: it is a model prediction, not the robot.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from snakevhc.app.link import wire
from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.scenario import ScenarioError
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


MAX_ROWS = 2000      # rows a shadow reply carries at most
MAX_HORIZON_S = 600.0


def shadow_key(robot: str) -> str:
    """The queryable a loop that can fork itself serves shadow runs on."""
    return f"snakevhc/{robot}/shadow"


def shadow_rows(rec: np.ndarray, k0: int, every: int = 10, max_rows: int = MAX_ROWS) -> np.ndarray:
    """Rows (t, TELEMETRY_FIELDS...) of records that start at period k0, sampled on the periods the
    loop's history uses (k multiple of ``every``; coarser by whole multiples beyond ``max_rows``)."""

    stride = max(1, int(every))
    while len(rec) // stride > max_rows:
        stride *= 2
    first = (-k0) % stride
    r = rec[first::stride]
    out = np.full((len(r), 1 + len(wire.TELEMETRY_FIELDS)), np.nan)
    out[:, 0] = r[:, REC["t"]]
    for i, k in enumerate(wire.TELEMETRY_FIELDS):
        if k in REC:
            out[:, 1 + i] = r[:, REC[k]]
    return out


def shadow_reply(sim: Simulation, body: dict, k0: int, every: int = 10, epoch: int = 0) -> dict:
    """The JSON reply of the shadow queryable for request ``{"set": {...}, "horizon_s": 60}``: rows
    (``fields``, ``rows`` with null for NaN) of the prediction from period k0, its P1-P4 and wall time."""

    if not isinstance(body, dict):
        return {"ok": False, "error": "the request must be a JSON object {\"set\": {...}, \"horizon_s\": s}"}
    changes = body.get("set") or {}
    horizon = body.get("horizon_s", DEFAULT_HORIZON_S)
    if not isinstance(changes, dict):
        return {"ok": False, "error": f"set: must be a table of dotted keys, got {type(changes).__name__}"}
    if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) or not 0 < horizon <= MAX_HORIZON_S:
        return {"ok": False, "error": f"horizon_s: must be in (0, {MAX_HORIZON_S:g}] s, got {horizon!r}"}
    try:
        res = shadow_run(sim, changes, float(horizon))
    except (ScenarioError, ValueError) as exc:
        return {"ok": False, "error": str(exc)}
    rows = shadow_rows(res.records, k0, every)
    m = res.metrics
    metrics = {k: _json_num(getattr(m, k, math.nan)) for k in ("P1", "P2", "P3", "P4")} if m is not None else {}
    return {"ok": True, "t0": res.t0, "k0": int(k0), "epoch": int(epoch), "horizon_s": float(horizon),
            "status": int(res.status), "wall_s": res.wall_s, "metrics": metrics,
            "fields": ["t", *wire.TELEMETRY_FIELDS], "rows": [[_json_num(v) for v in r] for r in rows.tolist()]}


def _json_num(v):
    v = float(v)
    return v if math.isfinite(v) else None


__all__ = ["shadow_run", "shadow_reply", "shadow_rows", "shadow_key", "ShadowResult", "DEFAULT_HORIZON_S"]

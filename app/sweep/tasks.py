"""One sweep task: a scenario (built-in name, file or raw dict) plus ordered ``KEY=VALUE`` overrides.

A task carries no arrays; a worker rebuilds the scenario exactly as ``snakevhc run NAME --set ...``
does (``load_scenario`` on the same override strings), so the metrics are bit-identical wherever
the task runs.
"""
from __future__ import annotations

import copy
import inspect
import math
import shlex
import time
from dataclasses import dataclass, field

from snakevhc.app.scenario.schema import apply_overrides, from_dict, load_scenario

METRICS = ("P1", "P2", "P3", "P4", "rms_dist")


@dataclass(frozen=True)
class Task:
    """``source``: scenario name/path or raw dict; ``overrides``: ``KEY=VALUE`` strings in order
    (fixed --set, duration, perturbation, grid point, seed); ``point``/``perturb``/``seed`` label it."""

    source: object
    overrides: tuple
    point: int = 0
    perturb: int = 0
    seed: int = 0
    labels: dict = field(default_factory=dict, compare=False)

    def scenario(self):
        """The validated scenario of this task."""
        if isinstance(self.source, dict):
            return from_dict(apply_overrides(copy.deepcopy(self.source), list(self.overrides)))
        return load_scenario(self.source, list(self.overrides))

    def command(self) -> str:
        """The ``snakevhc run`` command that replays this task (a named or file scenario only)."""
        if isinstance(self.source, dict):
            return "(scenario from the page: save it to a .toml file to replay)"
        args = ["snakevhc", "run", str(self.source)]
        for o in self.overrides:
            args += ["--set", o]
        return shlex.join(args)


def duration_overrides(duration) -> tuple:
    """``duration=T`` with the metric window on its second half (a scenario's own window may lie beyond T)."""
    if duration is None:
        return ()
    d = float(duration)
    return (f"duration={d!r}", f"window_start={d / 2!r}")


def make_tasks(source, points, perturbs=((),), seeds=(0,), fixed=(), duration=None) -> list[Task]:
    """Every point x perturbation x seed, in that nesting order (seed fastest)."""
    base = tuple(fixed) + duration_overrides(duration)
    out = []
    for i, pt in enumerate(points):
        for j, pb in enumerate(perturbs):
            for s in seeds:
                out.append(Task(source, base + tuple(pb) + tuple(pt) + (f"seed={int(s)}",), i, j, int(s)))
    return out


def _row(task: Task, res, wall: float) -> dict:
    m = res.metrics
    row = {"point": task.point, "perturb": task.perturb, "seed": task.seed}
    for k in METRICS:
        v = getattr(m, k, None) if (m is not None and res.ok) else None
        if isinstance(m, dict) and res.ok:
            v = m.get(k)
        row[k] = float(v) if v is not None else math.nan
    row.update(status="ok" if res.ok else "diverged", t_stop=float(res.t_stop),
               message=res.message, wall_s=wall)
    return row


def _run(sim, progress=None, chunk=None):
    """``sim.run`` as ``simulate`` calls it, keeping no per-period records where the runtime allows."""
    kw = {"keep_every": None} if "keep_every" in inspect.signature(sim.run).parameters else {}
    if chunk is not None:
        kw["chunk"] = chunk
    return sim.run(progress=progress, **kw)


def run_task(task: Task) -> dict:
    """Run one task headless to the end (or divergence): its row of the table."""
    from snakevhc.app.runtime.simulation import Simulation
    t0 = time.perf_counter()
    res = _run(Simulation(task.scenario()))
    return _row(task, res, time.perf_counter() - t0)


@dataclass(frozen=True)
class PruneRule:
    """A run is hopeless when, after the fraction ``after`` of its robot time, |h| is still above
    max(``h_frac`` x |h| at the end of the first chunk, ``h_min``): no progress towards the path.
    |h| is read every ``chunk_s`` seconds of robot time."""

    chunk_s: float = 5.0
    after: float = 0.5
    h_frac: float = 1.0
    h_min: float = 0.5


class _Hopeless(Exception):
    pass


def run_task_chunked(task: Task, rule: PruneRule | None = None) -> dict:
    """Run a task in chunks of ``rule.chunk_s`` robot seconds (``Simulation.run`` advancing the
    compiled loop chunk by chunk); stop it as soon as its |h| is hopeless.

    The row carries ``pruned`` and ``h_trace`` [(t, |h(t)|) at each chunk end], the intermediate
    values a tuner watches. A run that is not pruned gives exactly the metrics of ``run_task``
    (the runtime's metrics do not depend on the chunking).
    """
    from snakevhc.app.runtime.simulation import REC, Simulation
    rule = rule or PruneRule()
    t0 = time.perf_counter()
    sc = task.scenario()
    sim = Simulation(sc)
    ih = REC["h_true"] if "h_true" in REC else REC["h"]
    trace: list = []
    limit = [math.inf]

    def progress(frac):
        h = abs(float(sim.last_record[ih]))
        trace.append((sim.t, h))
        if len(trace) == 1:  # the reference the later chunks must improve on
            limit[0] = max(rule.h_frac * h, rule.h_min)
        elif frac < 1.0 and sim.t >= rule.after * sc.duration and not h <= limit[0]:
            raise _Hopeless(h)

    n_chunk = max(1, int(round(rule.chunk_s / sc.control_period)))
    try:
        res = _run(sim, progress, n_chunk)
    except _Hopeless as exc:
        row = {"point": task.point, "perturb": task.perturb, "seed": task.seed, **dict.fromkeys(METRICS, math.nan),
               "status": "pruned", "t_stop": sim.t, "wall_s": time.perf_counter() - t0,
               "message": (f"pruned at t = {sim.t:.3f} s: |h| = {exc.args[0]:.4g} > max({rule.h_frac:g} x |h| "
                           f"after the first chunk, {rule.h_min:g}) = {limit[0]:.4g}")}
    else:
        row = _row(task, res, time.perf_counter() - t0)
    row.update(pruned=row["status"] == "pruned", h_trace=trace)
    return row


def warm_up() -> float:
    """Load (or compile) the kernels in this process: one short run; returns its wall seconds."""
    t0 = time.perf_counter()
    for name in ("paper-circle", "paper-line-pd"):  # both controller kinds
        run_task(Task(name, ("duration=0.01", "window_start=0.0")))
    return time.perf_counter() - t0


__all__ = ["METRICS", "PruneRule", "Task", "duration_overrides", "make_tasks", "run_task", "run_task_chunked",
           "warm_up"]

"""Robust multi-objective tuning with Optuna over sweep tasks run on Dask.

Each trial's gains are run on every seed x perturbation (robust: the objectives are their
means); a run is stopped early when its |h| is hopeless (``PruneRule``). Optuna's pruners and
``trial.report`` do not support multi-objective studies, so the hopeless-|h| rule is applied
explicitly inside each task, which records its intermediate values (|h| at the end of each chunk of
robot time) in the trial's ``h_trace`` user attribute; a pruned run makes the trial PRUNED.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from snakevhc.app.sweep.grid import Range, SweepError, fmt_value
from snakevhc.app.sweep.tasks import METRICS, PruneRule, Task, make_tasks, run_task_chunked

_CON = re.compile(r"^\s*(\w+)\s*(<=|>=)\s*([-+0-9.eE]+)\s*$")


def parse_objectives(text: str) -> list[str]:
    """``rms_dist,P4`` -> ["rms_dist", "P4"] (every one minimised)."""
    objs = [s.strip() for s in text.split(",") if s.strip()]
    bad = [o for o in objs if o not in METRICS]
    if not objs or bad:
        raise SweepError(f"--objective {text}: choose from {', '.join(METRICS)}")
    if len(set(objs)) != len(objs):
        raise SweepError(f"--objective {text}: repeated objective")
    return objs


def parse_constraint(text: str) -> tuple:
    """``P3<=7`` -> ("P3", "<=", 7.0): a bound on a metric's robust mean."""
    m = _CON.match(text)
    if not m or m.group(1) not in METRICS:
        raise SweepError(f"--constraint {text}: expected METRIC<=VALUE or METRIC>=VALUE, METRIC one of "
                         f"{', '.join(METRICS)}")
    try:
        v = float(m.group(3))
    except ValueError:
        raise SweepError(f"--constraint {text}: {m.group(3)!r} is not a number") from None
    return m.group(1), m.group(2), v


def _violation(con, means) -> float:
    name, op, v = con
    x = means[name]
    if not math.isfinite(x):
        return math.inf
    return x - v if op == "<=" else v - x


@dataclass
class TuneSpec:
    """What to tune: scenario, ranges, objectives, constraints and the robust task set of a trial."""

    source: object
    ranges: list[Range]
    objectives: list[str]
    constraints: list = field(default_factory=list)
    seeds: tuple = (0,)
    perturbs: tuple = ((),)
    fixed: tuple = ()
    duration: float | None = None
    trials: int = 50
    rule: PruneRule = field(default_factory=PruneRule)
    sampler_seed: int = 0

    def tasks(self, params: dict) -> list[Task]:
        """The runs of one trial: every perturbation x seed with these parameter values."""
        pt = tuple(f"{k}={fmt_value(float(v))}" for k, v in params.items())
        return make_tasks(self.source, [pt], self.perturbs, self.seeds, self.fixed, self.duration)


def summarise(spec: TuneSpec, tasks, rows) -> dict:
    """A trial's robust result: per-objective mean and worst over its runs, their states and commands."""
    out = {"runs": [{"command": t.command(), **{k: r[k] for k in (*METRICS, "status", "message", "t_stop")}}
                    for t, r in zip(tasks, rows)]}
    states = {r["status"] for r in rows}
    out["state"] = "pruned" if "pruned" in states else ("diverged" if "diverged" in states else "ok")
    for m in METRICS:
        v = np.array([r[m] for r in rows], float)
        out[m] = float(np.mean(v)) if out["state"] == "ok" else None
        out[m + "_worst"] = float(np.max(v)) if out["state"] == "ok" else None
    return out


def evaluate(spec: TuneSpec, client, params: dict) -> dict:
    """Run one parameter set (e.g. the scenario's own gains) robustly, without pruning."""
    from snakevhc.app.sweep.engine import run_distributed
    tasks = spec.tasks(params) if params else make_tasks(spec.source, [()], spec.perturbs, spec.seeds, spec.fixed,
                                                         spec.duration)
    rows = run_distributed(client, tasks, fn=run_task_chunked, rule=PruneRule(after=math.inf))
    return summarise(spec, tasks, rows)


def tune(spec: TuneSpec, client, on_trial=None) -> dict:
    """Run the study on the Dask client (as many trials in flight as the cluster has threads)."""
    import optuna
    from distributed import as_completed

    from snakevhc.app.sweep.engine import submit

    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def constraints(ft):
        return ft.user_attrs.get("constraint", [math.inf] * len(spec.constraints))

    # Optuna >= 5 takes constraints from Trial.set_constraint; older ones from constraints_func
    per_trial = hasattr(optuna.trial.Trial, "set_constraint")
    kw = {"constraints_func": constraints} if spec.constraints and not per_trial else {}
    sampler = optuna.samplers.TPESampler(seed=spec.sampler_seed, multivariate=True, **kw)
    study = optuna.create_study(directions=["minimize"] * len(spec.objectives), sampler=sampler)
    slots = max(1, sum(client.nthreads().values()))
    pending: dict = {}      # trial number -> (trial, params, tasks, futures)
    owner: dict = {}        # future key -> trial number
    done_rows: dict = {}    # trial number -> {task index: row}
    results: list[dict] = []
    ac = as_completed()
    asked = 0

    def ask():
        nonlocal asked
        tr = study.ask()
        params = {r.key: tr.suggest_float(r.key, r.lo, r.hi, log=r.log) for r in spec.ranges}
        tasks = spec.tasks(params)
        futs = submit(client, tasks, run_task_chunked, rule=spec.rule)
        pending[tr.number] = (tr, params, tasks, futs)
        done_rows[tr.number] = {}
        for i, f in enumerate(futs):
            owner[f.key] = (tr.number, i)
            ac.add(f)
        asked += 1

    while asked < spec.trials and len(pending) < slots:
        ask()
    while pending:
        fut = next(ac)
        if fut.key not in owner:
            continue
        num, i = owner.pop(fut.key)
        if num not in pending or fut.cancelled():
            continue
        row = fut.result()
        done_rows[num][i] = row
        tr, params, tasks, futs = pending[num]
        if row["status"] == "pruned":  # one hopeless run settles the trial: stop its other runs
            others = [f for f in futs if f.key in owner]
            for f in others:
                owner.pop(f.key, None)
            client.cancel(others)
        elif len(done_rows[num]) < len(tasks):
            continue
        del pending[num]
        rows = [done_rows[num].get(j) for j in range(len(tasks))]
        got = [(t, r) for t, r in zip(tasks, rows) if r is not None]
        s = summarise(spec, [t for t, _ in got], [r for _, r in got])
        tr.set_user_attr("h_trace", [r.get("h_trace", []) for r in rows if r is not None])
        rec = {"trial": num, **params, **s}
        if s["state"] == "ok":
            means = {m: s[m] for m in METRICS}
            if spec.constraints:
                c = [_violation(con, means) for con in spec.constraints]
                tr.set_user_attr("constraint", c)
                if per_trial:
                    for (name, op, v), x in zip(spec.constraints, c):
                        tr.set_constraint(f"{name}{op}{v:g}", x)
                rec["feasible"] = all(x <= 0 for x in c)
            else:
                rec["feasible"] = True
            study.tell(tr, [means[o] for o in spec.objectives])
        elif s["state"] == "pruned":
            rec["feasible"] = False
            study.tell(tr, state=optuna.trial.TrialState.PRUNED)
        else:
            rec["feasible"] = False
            study.tell(tr, state=optuna.trial.TrialState.FAIL)
        results.append(rec)
        if on_trial:
            on_trial(rec)
        if asked < spec.trials:
            ask()
    results.sort(key=lambda r: r["trial"])
    return {"trials": results, "front": pareto_front(results, spec.objectives)}


def pareto_front(results: list[dict], objectives) -> list[dict]:
    """The feasible finished trials that no other feasible trial dominates, by the first objective."""
    ok = [r for r in results if r["state"] == "ok" and r.get("feasible")]
    front = []
    for r in ok:
        a = [r[o] for o in objectives]
        dominated = any(all(q[o] <= x for o, x in zip(objectives, a)) and any(q[o] < x for o, x in zip(objectives, a))
                        for q in ok if q is not r)
        if not dominated:
            front.append(r)
    return sorted(front, key=lambda r: [r[o] for o in objectives])


__all__ = ["TuneSpec", "evaluate", "pareto_front", "parse_constraint", "parse_objectives", "summarise", "tune"]

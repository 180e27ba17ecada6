"""The sweep table: one row per task, aggregates over seeds (and perturbations) per grid point."""
from __future__ import annotations

import csv
import json
import math

import numpy as np

from snakevhc.app.sweep.tasks import METRICS


def _key_values(overrides) -> dict:
    return dict(o.split("=", 1) for o in overrides)


def task_rows(tasks, rows, axes_keys, perturbs=None) -> list[dict]:
    """Each task's row with its swept values, its perturbation (``KEY=VALUE&...``) and replay command."""
    out = []
    for t, r in zip(tasks, rows):
        kv = _key_values(t.overrides)
        d = {k: float(kv[k]) if _isnum(kv[k]) else kv[k] for k in axes_keys}
        if perturbs is not None:
            d["perturbation"] = "&".join(perturbs[t.perturb]) or "nominal"
        d.update(r)
        d["command"] = t.command()
        d.pop("h_trace", None)
        out.append(d)
    return out


def _isnum(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def aggregate(rows: list[dict], axes_keys) -> list[dict]:
    """Per grid point: runs, diverged count, and for every metric its mean and worst (max: lower is
    better for P1-P4 and rms_dist) over the point's seeds and perturbations. A diverged run makes
    the point's mean and worst nan and is listed in ``diverged`` (with when and why)."""
    points: dict = {}
    for r in rows:
        points.setdefault(r["point"], []).append(r)
    out = []
    for p in sorted(points):
        rs = points[p]
        d = {"point": p, **{k: rs[0][k] for k in axes_keys}, "runs": len(rs),
             "diverged": sum(r["status"] in ("diverged", "error") for r in rs)}
        for m in METRICS:
            v = np.array([r[m] for r in rs], float)
            bad = d["diverged"] > 0 or not np.all(np.isfinite(v) | np.isinf(v))
            d[f"{m}_mean"] = math.nan if bad else float(np.mean(v))
            d[f"{m}_worst"] = math.nan if bad else float(np.max(v))
        d["status"] = "ok" if d["diverged"] == 0 else "; ".join(
            f"seed {r['seed']} perturb {r['perturb']}: {r['message']}" for r in rs if r["status"] != "ok")
        out.append(d)
    return out


def clean(v):
    """A value for JSON: nan -> None, +-inf -> "inf"/"-inf"."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def clean_tree(v):
    """``clean`` applied through nested dicts, lists and tuples."""
    if isinstance(v, dict):
        return {str(k): clean_tree(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [clean_tree(x) for x in v]
    return clean(v)


def write(path: str, runs: list[dict], points: list[dict], meta: dict) -> None:
    """``.csv``: one line per run (the aggregates in ``FILE.points.csv``); ``.json``: everything."""
    if path.endswith(".json"):
        with open(path, "w") as f:
            json.dump({"meta": meta, "runs": [{k: clean(v) for k, v in r.items()} for r in runs],
                       "points": [{k: clean(v) for k, v in p.items()} for p in points]}, f, indent=1)
        return
    if not path.endswith(".csv"):
        raise ValueError(f"--out must end in .csv or .json, got {path!r}")
    for rows, p in ((runs, path), (points, path[:-4] + ".points.csv")):
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})


def _f(v):
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def text_table(points: list[dict], axes_keys, stat: str = "mean") -> str:
    """The aggregated table as aligned text (one line per grid point)."""
    cols = list(axes_keys) + ["runs", "diverged"] + [f"{m}_{stat}" for m in METRICS]
    cells = [[_f(p[c]) for c in cols] for p in points]
    width = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(cols, width))]
    lines += ["  ".join(x.rjust(w) for x, w in zip(r, width)) for r in cells]
    for p in points:
        if p["diverged"]:
            lines.append(f"point {p['point']} ({', '.join(f'{k}={_f(p[k])}' for k in axes_keys)}) diverged: "
                         f"{p['status']}")
    return "\n".join(lines)


__all__ = ["aggregate", "clean", "clean_tree", "task_rows", "text_table", "write"]

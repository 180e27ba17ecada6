"""Compare runs: pinned references and a shadow prediction beside the current run (pure).

A :class:`Pinned` run is a snapshot of rows (columns ``HIST_FIELDS``, column 0 = robot t) with
its P1-P4, named by what differs from the current set: the change log's keys changed since the
pin, old -> new (``K_tran 0.6 → 1.0``). Overlays are drawn at the same ROBOT time as the current
run; every series keeps its own x samples (the others are NaN there), so no series is resampled.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from snakevhc.app.dashboard.numbers import format_metric
from snakevhc.app.dashboard.plotdata import envelope

METRICS = (("P1", ""), ("P2", " s"), ("P3", " N m"), ("P4", " N m"))
MAX_PINS = 3


@dataclass
class Pinned:
    """A reference run: rows in robot time, its P1-P4, and what it is."""

    name: str                  # "run at t = 12.3 s", "recording run.mcap", "prediction"
    rows: np.ndarray           # (m, len(HIST_FIELDS))
    metrics: dict              # P1..P4 -> float (NaN if unknown)
    log_n: int = 0             # change-log entries existing when pinned
    kind: str = "run"          # run | recording | prediction
    note: str = ""             # extra words shown with it (e.g. "model prediction")
    values: dict = field(default_factory=dict)


def what_differs(log, log_n: int, fmt=None) -> str:
    """'K_tran 0.6 → 1.0' for every key the change log changed after entry log_n (net: keys changed
    and changed back are left out); '' when nothing differs."""
    fmt = fmt or _short
    first_old, last_new = {}, {}
    for c in list(log.entries):
        if c.n <= log_n:
            continue
        for k, v in c.old.items():
            first_old.setdefault(k, v)
        last_new.update(c.new)
    out = []
    for k, old in first_old.items():
        new = last_new.get(k)
        if new == old:
            continue
        out.append(f"{k.rsplit('.', 1)[-1]} {fmt(old)} → {fmt(new)}")
    return ", ".join(out)


def parse_proposal(text: str, keys) -> dict:
    """'K_tran = 1.0; gait.v = 0.08' -> {'gains.K_tran': 1.0, 'gait.v': 0.08}: dotted scenario keys (or a
    name that ends exactly one of ``keys``), values in scenario units; NumberError naming what is wrong."""
    from snakevhc.app.dashboard.numbers import NumberError, parse_number
    out = {}
    for part in (p.strip() for p in str(text or "").split(";")):
        if not part:
            continue
        if "=" not in part:
            raise NumberError(f"{part!r}: write key = value (entries separated by ';')")
        k, v = (x.strip() for x in part.split("=", 1))
        if "." not in k:
            hits = [key for key in keys if key.rsplit(".", 1)[-1] == k]
            if len(hits) != 1:
                raise NumberError(f"{k!r}: " + ("ambiguous: " + " or ".join(hits) if hits else
                                               "unknown name (use a dotted scenario key, e.g. gains.K_tran)"))
            k = hits[0]
        out[k] = parse_number(v, k)
    return out


def last_n(log) -> int:
    """The number of the newest change-log entry (0 if none)."""
    entries = list(log.entries)
    return entries[-1].n if entries else 0


def from_timeline(tl, fields, name: str) -> Pinned:
    """A recording's telemetry (``app.record.timeline.Timeline``) as a pinned run: columns by name
    (robot ``t`` if recorded, else the recording time), NaN for fields it lacks, its last P1-P4."""
    n = len(tl)
    rows = np.full((n, len(fields)), np.nan)
    for i, f in enumerate(fields):
        if f in tl.columns:
            rows[:, i] = tl.columns[f]
    if "t" not in tl.columns:
        rows[:, 0] = tl.t_rec
    keep = np.isfinite(rows[:, 0])
    rows = rows[keep]
    if len(rows) > 1:  # one run: a reset inside the recording starts again at t = 0; keep the first run
        back = np.flatnonzero(np.diff(rows[:, 0]) < 0)
        if len(back):
            rows = rows[: back[0] + 1]
    metrics = {}
    for k, _ in METRICS:
        col = tl.columns.get(k)
        fin = col[np.isfinite(col)] if col is not None else np.zeros(0)
        metrics[k] = float(fin[-1]) if len(fin) else math.nan
    return Pinned(name, rows, metrics, kind="recording")


def label_of(pin: Pinned, log) -> str:
    """The name a pinned run is shown with: what differs from it now, else its own name."""
    if pin.kind == "prediction":
        return f"prediction ({pin.name})"
    diff = what_differs(log, pin.log_n) if pin.kind == "run" else ""
    return f"{pin.name}: {diff}" if diff else f"{pin.name} (same set)"


def metrics_markdown(current: dict, pins: list, labels: list) -> str:
    """P1-P4 of the current run beside each pinned run, with deltas (pinned - current)."""
    head = "| | current | " + " | ".join(_md(lab) for lab in labels) + " |"
    lines = [head, "|---" * (2 + len(pins)) + "|"]
    for k, unit in METRICS:
        c = current.get(k, math.nan)
        cells = [format_metric(c, unit)]
        for p in pins:
            v = p.metrics.get(k, math.nan)
            d = v - c if _finite(v) and _finite(c) else math.nan
            cells.append(format_metric(v, unit) + (f" (Δ {d:+.3g})" if _finite(d) else ""))
        lines.append(f"| **{k}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def chart(x, ys, overlays, lo, hi, bins):
    """One chart's data: the current series (x, ys) and each overlay (x_o, ys_o), each envelope-decimated
    on [lo, hi], on the union of their x samples; a series is NaN where it has no sample.

    Returns (x_union, [series ...]) with len(ys) * (1 + len(overlays)) series: the current ones first,
    then each overlay's in order."""
    parts = [envelope(x, ys, lo, hi, bins)] + [envelope(xo, yo, lo, hi, bins) for xo, yo in overlays]
    parts = [(np.asarray(px, float), [np.asarray(y, float) for y in py]) for px, py in parts]
    if not overlays:
        return parts[0]
    xu = np.unique(np.concatenate([px for px, _ in parts])) if any(len(px) for px, _ in parts) else np.zeros(0)
    out = []
    for px, py in parts:
        idx = np.searchsorted(xu, px)
        for y in py:
            col = np.full(len(xu), np.nan)
            col[idx] = y
            out.append(col)
    return xu, out


def in_window(rows, t_now: float, seconds: float, lo: float, hi: float):
    """(x, rows) of overlay rows in the chart's x coordinates: t - t_now for a window, t for the whole run."""
    if not len(rows):
        return np.zeros(0), rows
    x = rows[:, 0] - t_now if math.isfinite(seconds) else rows[:, 0].copy()
    k = (x >= lo) & (x <= hi)
    return x[k], rows[k]


def _finite(v):
    return isinstance(v, float) and math.isfinite(v)




def _short(v):
    from snakevhc.app.dashboard.numbers import format_number
    return format_number(v) if isinstance(v, float) else str(v)


def _md(s):
    return str(s).replace("|", "\\|")

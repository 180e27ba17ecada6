"""Plots tab: the paper's Figs. 4-10 over a window of ROBOT time, min/max per pixel.

Each chart gets an explicit x range (``[-window, 0]`` relative to the newest row, or
``[0, nice]`` for the whole run), so a chart drawn while its tab was hidden, after a
tab switch or after a reload shows the window, not uPlot's fit of the first sample.
"""
from __future__ import annotations

import math

import numpy as np
import viser

from snakevhc.app.dashboard.observer import HIST_FIELDS
from snakevhc.app.dashboard.plotdata import envelope, window

WINDOWS = {"last 20 s": 20.0, "last 60 s": 60.0, "last 300 s": 300.0, "whole run": math.inf}
BINS = 600  # envelope bins per chart (about one per pixel of a chart in the side panel)
PLOTS = [  # (title, y unit, [(field, label, colour)])  — the paper's Figs. 4-10
    ("h(p) — Fig. 4", "h [m]", [("h", "h", "#1f77b4")]),
    ("v_t and v_ref — Fig. 8", "[m/s]", [("v_t", "v_t", "#1f77b4"), ("v_ref", "v_ref", "#d62728")]),
    ("θ̃_N — Fig. 9", "[rad]", [("theta_N_err", "θ̃_N", "#2ca02c")]),
    ("φ0 — Fig. 5", "[rad]", [("phi0", "φ0", "#9467bd")]),
    ("λ̇ — Fig. 6", "[rad/s]", [("lam_dot", "λ̇", "#8c564b")]),
    ("‖u‖ — Fig. 10", "[N m]", [("u_norm", "‖u‖", "#ff7f0e")]),
]
COL = {k: i for i, k in enumerate(HIST_FIELDS)}


def _scales(lo, hi):
    return {"x": viser.uplot.Scale(time=False, auto=False, range=(float(lo), float(hi))),
            "y": viser.uplot.Scale(auto=True)}


def _axes(xlabel, ylabel):
    # a wide y axis: uPlot clips labels that do not fit, and the minus sign goes first
    return (viser.uplot.Axis(label=xlabel, size=40),
            viser.uplot.Axis(label=ylabel, size=64, labelSize=18))


class PlotsPanel:
    def __init__(self, dash):
        self.dash = dash
        gui = dash.server.gui
        self.window = gui.add_dropdown("Window", tuple(WINDOWS), initial_value="last 20 s",
                                       hint="Robot time shown: the last seconds, or the whole run")
        self.metrics_md = gui.add_markdown("P1–P4: –")
        self.plots = []
        self.range = (-20.0, 0.0)
        self._drawn = None
        self.pushes = 0
        for title, unit, series in PLOTS:
            data = (np.zeros(0),) + tuple(np.zeros(0) for _ in series)
            ser = (viser.uplot.Series(label="t [s]"),) + tuple(
                viser.uplot.Series(label=lab, stroke=col, width=1.5) for _, lab, col in series)
            h = gui.add_uplot(data, ser, title=title, scales=_scales(*self.range),
                              axes=_axes("t − t_now [s]", unit), aspect=2.2)
            self.plots.append((h, [f for f, _, _ in series], unit))
        self.window.on_update(dash.safe(lambda ev: self.push(force=True)))

    def push(self, force=False):
        """Send the window's rows if they changed since the last push."""
        obs = self.dash.obs
        win = WINDOWS.get(self.window.value, 20.0)
        key = (obs.version, win)
        if key == self._drawn and not force:
            return False
        self._drawn = key
        H = obs.history()
        H, x, rng = window(H, win)
        xlabel = "t − t_now [s] (robot time)" if math.isfinite(win) else "t [s] (robot time)"
        new_range = rng != self.range
        self.range = rng
        with self.dash.server.atomic():
            for h, fields, unit in self.plots:
                xs, ys = envelope(x, [H[:, COL[f]] for f in fields], rng[0], rng[1], BINS)
                if new_range:
                    h.scales = _scales(*rng)
                    h.axes = _axes(xlabel, unit)
                h.data = (np.ascontiguousarray(xs, np.float64),) + tuple(np.ascontiguousarray(y) for y in ys)
        tele = obs.tele
        if tele is not None:
            v = tele.values
            sc = self.dash.sc
            ws = sc.window_start if sc.window_start is not None else sc.duration / 2
            self.metrics_md.content = (f"Live metrics (section IX, window from t = {ws:g} s): "
                                       f"**P1** {_fmt(v['P1'])} · **P2** {_fmt(v['P2'], ' s')} · "
                                       f"**P3** {_fmt(v['P3'], ' N m')} · **P4** {_fmt(v['P4'], ' N m')}")
        self.pushes += 1
        return True


def _fmt(v, unit=""):
    if not isinstance(v, float) or math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.4g}{unit}"

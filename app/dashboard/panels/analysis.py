"""Analysis tab: the linear loops of the ACTIVE controller (control.analysis)."""
from __future__ import annotations

from snakevhc.control.analysis import report_markdown


def build(dash):
    dash.analysis_md = dash.server.gui.add_markdown("")


def show(dash, an, sc):
    name = "PD baseline (64)-(67)" if sc.controller == "pd" else "VHC (57)-(63)"
    dash.analysis_md.content = f"**Controller: {name}.** " + report_markdown(an)

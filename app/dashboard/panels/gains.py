"""Gains tab: the VHC gains (Table II), the PD baseline's gains, paper defaults."""
from __future__ import annotations

from snakevhc.app.dashboard.fields import NumberField
from snakevhc.app.dashboard.specs import PD_GAINS, VHC_GAINS


def build(dash):
    gui = dash.server.gui
    dash.gains_md = gui.add_markdown("")
    with gui.add_folder("VHC gains (57)-(63)") as dash.vhc_folder:
        for spec in VHC_GAINS:
            dash.bank.add(NumberField(gui, spec, dash.sc, dash.on_field_text))
    with gui.add_folder("PD baseline gains (64)-(67)") as dash.pd_folder:
        for spec in PD_GAINS:
            dash.bank.add(NumberField(gui, spec, dash.sc, dash.on_field_text))
    b = gui.add_button("Paper defaults", hint="Table I/II gains, gait, friction, no noise; section IX PD gains")
    b.on_click(dash.safe(dash.on_paper_defaults))


def show_active(dash, sc):
    dash.gains_md.content = (f"Active controller: **{sc.controller.upper()}** — "
                             + ("the VHC gains drive the robot; the PD gains apply if you reset with PD."
                                if sc.controller == "vhc" else
                                "the PD gains drive the robot; the VHC gains apply if you reset with VHC."))

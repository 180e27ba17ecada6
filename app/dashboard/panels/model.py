"""Model tab: gait, noise, friction (plant and belief), torque limit, φ0 placement."""
from __future__ import annotations

from snakevhc.app.dashboard.fields import NumberField
from snakevhc.app.dashboard.specs import MODEL


def build(dash):
    gui = dash.server.gui
    for spec in MODEL:
        dash.bank.add(NumberField(gui, spec, dash.sc, dash.on_field_text))
    dash.phi0 = gui.add_dropdown("φ0 placement", ("all", "head"), initial_value=dash.sc.vhc.phi0,
                                 hint="φ0 on every joint (errata, works) or on the head joint only, as (10b) prints")
    dash.phi0.on_update(dash.safe(dash.on_phi0))

"""The replay timeline on the Plots tab: shown when the robot is a replayed recording (``snakevhc replay``).

A slider over the recording's time (it follows the replay's status; moving it sends ``pause``/``resume`` with ``t``),
play/pause at a speed (``resume`` with ``speed``, ``pause``), and the recording's events and
parameter changes as marks: a list to jump to (a little before the mark) and points on the plots.
"""
from __future__ import annotations

import math

SPEEDS = {"0.5×": 0.5, "1×": 1.0, "2×": 2.0, "5×": 5.0, "10×": 10.0}
LEAD_S = 1.0  # a jump to a mark lands this long before it, so the plots show it happen


class ReplayPanel:
    def __init__(self, dash):
        self.dash = dash
        gui = dash.server.gui
        self.info = None
        self.folder = gui.add_folder("Replay timeline", visible=False)
        with self.folder:
            self.md = gui.add_markdown("")
            self.slider = gui.add_slider("Recording time [s]", min=0.0, max=1.0, step=0.1, initial_value=0.0)
            self.slider.on_update(dash.safe(self.on_slider))
            bar = gui.add_button_group("Replay", ("Play", "Pause"))
            bar.on_click(dash.safe(self.on_bar))
            self.speed = gui.add_dropdown("Replay speed", tuple(SPEEDS), initial_value="1×")
            self.speed.on_update(dash.safe(self.on_speed))
            self.marks = gui.add_dropdown("Go to mark", ("(no marks)",), initial_value="(no marks)")
            go = gui.add_button("Go to this mark")
            go.on_click(dash.safe(self.on_go))

    def refresh(self):
        """Show the timeline when the robot is a replay; follow the replay's recording time."""
        info = self.dash.obs.replay
        if info != self.info:
            self.info = info
            self.folder.visible = info is not None
            if info is not None:
                self.slider.max = max(float(info["duration_s"]), 0.1)
                opts = tuple(f"{i + 1}. t = {t:.2f} s · {label}" for i, (t, _k, label) in enumerate(info["marks"]))
                self.marks.options = opts or ("(no marks)",)
                self.marks.value = self.marks.options[0]
        if info is None:
            return
        st = self.dash.obs.status or {}
        if st.get("mode") == "replay" and isinstance(st.get("t_rec"), float):
            self.slider.value = min(max(round(st["t_rec"], 1), 0.0), self.slider.max)
            self.dash._set_md(self.md, f"Replaying **{info['file']}** ({info['duration_s']:.1f} s): at "
                              f"{st['t_rec']:.1f} s, {st.get('speed', 1):g}×" + (", paused" if st.get("paused") else "")
                              + ". The points on the plots are its events and parameter changes.")

    def offset(self):
        """Robot time minus recording time now (None if unknown): maps the marks onto the plots' axis."""
        st, state = self.dash.obs.status or {}, self.dash.obs.state
        if self.info is None or state is None or st.get("mode") != "replay" or not isinstance(st.get("t_rec"), float):
            return None
        return state.t - st["t_rec"]

    def mark_times(self):
        """The marks' robot times (recording time + the current offset), or []."""
        off = self.offset()
        if off is None or not math.isfinite(off):
            return []
        return [t + off for t, _k, _l in self.info["marks"]]

    def seek(self, t):
        """Go to recording time t, staying paused or playing as the replay is."""
        st = self.dash.obs.status or {}
        if st.get("paused"):
            self.dash.obs.event("pause", t=float(t))
        else:
            self.dash.obs.event("resume", t=float(t), speed=SPEEDS[self.speed.value])

    def on_slider(self, ev):
        if ev.client is not None:
            self.seek(ev.target.value)

    def on_bar(self, ev):
        if ev.target.value == "Play":
            self.dash.obs.event("resume", speed=SPEEDS[self.speed.value])
        else:
            self.dash.obs.event("pause")

    def on_speed(self, ev):
        if ev.client is not None:
            self.dash.obs.event("resume", speed=SPEEDS[ev.target.value])

    def on_go(self, ev):
        v = self.marks.value
        if self.info is None or not v[:1].isdigit():
            return
        t = self.info["marks"][int(v.split(".", 1)[0]) - 1][0]
        self.seek(max(0.0, t - LEAD_S))
        self.dash.say(f"replay: to {max(0.0, t - LEAD_S):.1f} s, {LEAD_S:g} s before {v.split('· ', 1)[-1]}",
                      client=ev.client)

"""Files tab: the run (robot-time history) as CSV/NPZ, the scenario as TOML, load a scenario."""
from __future__ import annotations

import io

import numpy as np
import tomllib

from snakevhc.app.dashboard.observer import HIST_FIELDS
from snakevhc.app.link.params import SETTABLE
from snakevhc.app.scenario import ScenarioError, from_dict


def export_columns(H):
    """(fields, columns) of history H without the columns the loop never filled (all NaN)."""
    keep = [i for i in range(H.shape[1]) if i == 0 or not np.all(np.isnan(H[:, i]))] if len(H) else \
        list(range(H.shape[1]))
    return [HIST_FIELDS[i] for i in keep], H[:, keep]


class FilesPanel:
    def __init__(self, dash):
        self.dash = dash
        gui = dash.server.gui
        b = gui.add_button_group("Download run", ("CSV", "NPZ"))
        b.on_click(dash.safe(self.on_download))
        self.save_sc = gui.add_button("Save scenario (TOML)")
        self.save_sc.on_click(dash.safe(self.on_save))
        self.load_sc = gui.add_upload_button("Load scenario (TOML)", mime_type=".toml,text/plain,application/toml")
        self.load_sc.on_upload(dash.safe(self.on_load))
        self.md = gui.add_markdown("")

    def describe_source(self):
        obs = self.dash.obs
        self.md.content = ("The run is sampled in robot time: "
                           + ("the loop's history rows." if obs.rows_source == "history" else
                              "one telemetry row per new robot time (the loop publishes no history).")
                           + " Columns the loop never filled are left out; the change log is in the NPZ.")

    def on_download(self, ev):
        dash = self.dash
        H = dash.obs.history()
        fields, C = export_columns(H)
        if ev.target.value == "CSV":
            buf = io.StringIO()
            np.savetxt(buf, C, delimiter=",", header=",".join(fields), comments="", fmt="%.9g")
            ev.client.send_file_download("snakevhc-run.csv", buf.getvalue().encode(), save_immediately=True)
        else:
            buf = io.BytesIO()
            np.savez_compressed(buf, **{k: C[:, i] for i, k in enumerate(fields)},
                                scenario=np.array(dash.sc.to_toml()),
                                change_log=np.array(dash.edits.log.markdown(limit=10_000)))
            ev.client.send_file_download("snakevhc-run.npz", buf.getvalue(), save_immediately=True)
        dash.say(f"sent {len(H)} rows × {len(fields)} columns as {ev.target.value}", client=ev.client)

    def on_save(self, ev):
        sc = self.dash.sc
        ev.client.send_file_download(f"{sc.name}.toml", sc.to_toml().encode(), save_immediately=True)

    def on_load(self, ev):
        dash = self.dash
        f = ev.target.value
        try:
            raw = tomllib.loads(f.content.decode("utf-8"))
            sc = from_dict(raw)
        except (UnicodeDecodeError, tomllib.TOMLDecodeError, ScenarioError) as exc:
            dash.say(f"{f.name}: not loaded: {exc}", bad=True, client=ev.client)
            return
        live = {k: raw.get(k, {}) for k in SETTABLE}
        ch = {"robot": raw.get("robot", {}), "initial": raw.get("initial", {}), "controller": sc.controller}

        def reset(_entry):
            dash.n_links.value = str(sc.robot.N)
            dash.ctrl.value = sc.controller
            dash.send_reset(ch, ev.client, f"loaded {f.name} ({sc.name})")

        dash.edits.propose(live, ev.client, "Files", f"loaded {f.name}", on_done=reset)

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
        self.load_rec = gui.add_upload_button("Pin a recording (.mcap)", mime_type=".mcap,application/octet-stream",
                                              hint="Overlay a recorded run on the Plots tab as a reference")
        self.load_rec.on_upload(dash.safe(self.on_load_recording))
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

    def on_load_recording(self, ev):
        """Read an uploaded MCAP recording's telemetry and pin it on the Plots tab."""
        import tempfile

        from snakevhc.app.dashboard.compare import from_timeline
        from snakevhc.app.record.timeline import load_timeline
        dash, f = self.dash, ev.target.value
        with tempfile.NamedTemporaryFile(suffix=".mcap") as tmp:
            tmp.write(f.content)
            tmp.flush()
            try:
                tl = load_timeline(tmp.name, every=max(1, len(f.content) // 50_000_000 + 1))
            except Exception as exc:  # noqa: BLE001 - any unreadable file is a message, not a crash
                dash.say(f"{f.name}: not a readable recording: {type(exc).__name__}: {exc}", bad=True,
                         client=ev.client)
                return
        if not len(tl):
            dash.say(f"{f.name}: the recording has no telemetry rows", bad=True, client=ev.client)
            return
        dash.plots.pin(from_timeline(tl, HIST_FIELDS, f"recording {f.name}"), ev.client)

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

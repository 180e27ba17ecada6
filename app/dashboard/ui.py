"""The viser page: scene, controls, path drawing, plots, analysis, robot status, files.

Everything it shows comes from an :class:`Observer` (Zenoh); everything it changes goes
out as a params request or an event. Callbacks only validate and send; one render thread
pushes the scene at <= 50 Hz and the plots at a few Hz inside ``server.atomic()``.
"""
from __future__ import annotations

import functools
import io
import math
import threading
import time
import tomllib
import traceback

import numpy as np
import viser

from snakevhc.app.link import wire
from snakevhc.control.analysis import analyse, report_markdown
from snakevhc.app.dashboard.drawing import DrawState, ground_hit
from snakevhc.app.dashboard.observer import HIST_FIELDS
from snakevhc.app.runtime.status import STATUS_LAMDOT, STATUS_NONFINITE, STATUS_PHI0, STATUS_TEXT
from snakevhc.app.dashboard import sweep_panel
from snakevhc.app.link.params import SETTABLE
from snakevhc.app.scenario import ScenarioError, from_dict
from snakevhc.sim.state import link_positions

SCENE_HZ = 50.0
PLOT_HZ = 4.0
TRAIL_MAX = 4000
INF_WIRE = 1e300
SCALES = {"0.1×": 0.1, "0.2×": 0.2, "0.5×": 0.5, "1×": 1.0, "2×": 2.0, "5×": 5.0, "10×": 10.0, "20×": 20.0,
          "50×": 50.0, "100×": 100.0, "as fast as possible": 0.0}
WINDOWS = {"last 20 s": 20.0, "last 60 s": 60.0, "last 300 s": 300.0, "whole run": math.inf}
DEG = 180.0 / math.pi
DEBOUNCE_S = 0.4

# (dotted key, label, hint, getter(sc) -> UI value, UI value -> scenario value, step)
_g = lambda name: (lambda sc: getattr(sc.vhc.gains, name))  # noqa: E731
PARAMS = {
    "Gains": [
        ("gains.K_P", "K_P [1/s²]", "Body-shape stiffness, (15)/(57). Table II: 10 (× I_{N-1})", _g("K_P"), float, 0.01),
        ("gains.K_D", "K_D [1/s]", "Body-shape damping, (15)/(57). Table II: 10 (× I_{N-1})", _g("K_D"), float, 0.01),
        ("gains.eps", "ε [s]", "Head-angle high gain 1/ε, (19)/(59). Table II: 0.1", _g("eps"), float, 0.0001),
        ("gains.k_N", "k_N [1/s]", "Head-angle convergence rate, (19)/(21). Table II: 10", _g("k_N"), float, 0.01),
        ("gains.k1", "k1 [1/s²]", "φ0 compensator stiffness, (19). Table II: 1", _g("k1"), float, 0.01),
        ("gains.k2", "k2 [1/s]", "φ0 compensator damping, (19). Table II: 1", _g("k2"), float, 0.01),
        ("gains.K_z", "K_z [1/s]", "Speed loop z = λ̇ + K_λ Δv_t decay, (33)/(60). Table II: 50", _g("K_z"), float, 0.01),
        ("gains.K_lam", "K_λ [rad/m]", "Speed error gain, (33)/(60). Table II: 50", _g("K_lam"), float, 0.01),
        ("gains.K_tran", "K_tran [1/s]", "Transversal gain of μ(p), (48)/(61). Table II: 0.6", _g("K_tran"), float, 0.001),
        ("gains.v", "v [m/s]", "Speed along the path of μ(p), (48)/(61). Table II: 0.05", _g("v"), float, 0.001),
    ],
    "Gait & noise": [
        ("gait.alpha", "α [deg]", "Gait amplitude Φ_i = α sin(λ + (i-1)δ), (10). Table II: 30°",
         lambda sc: sc.vhc.gait.alpha * DEG, lambda v: float(v) / DEG, 0.1),
        ("gait.delta", "δ [deg]", "Gait phase shift between joints, (10). Table II: 72°",
         lambda sc: sc.vhc.gait.delta * DEG, lambda v: float(v) / DEG, 0.1),
        ("noise.sigma_theta", "σ_θ [rad]", "Noise on every link angle (Test 1: 0.07)", lambda sc: sc.noise.sigma_theta,
         float, 0.001),
        ("noise.sigma_p", "σ_p [m]", "Noise on the CM position (Test 2)", lambda sc: sc.noise.sigma_p, float, 0.001),
        ("noise.hold", "noise hold [s]", "Each noise sample is held this long (0: one per period)",
         lambda sc: sc.noise.hold, float, 0.001),
    ],
}
FRICTION = [  # sent together so that the plant's and the controller's coefficients stay independent
    ("model.c_t", "belief c_t [N s/m]", "Controller's tangential friction belief (Test 3: 0.9 × 0.5)",
     lambda sc: sc.vhc.model.c_t),
    ("model.c_n", "belief c_n [N s/m]", "Controller's normal friction belief (Test 3: 0.9 × 3)",
     lambda sc: sc.vhc.model.c_n),
    ("robot.c_t", "plant c_t [N s/m]", "The robot's tangential friction, Table I: 0.5", lambda sc: sc.robot.c_t),
    ("robot.c_n", "plant c_n [N s/m]", "The robot's normal friction, Table I: 3", lambda sc: sc.robot.c_n),
]
PRESETS = {
    "paper circle (R = 2 m)": {"kind": "circle", "radius": 2.0, "center": [0.0, 0.0]},
    "circle R = 3 m": {"kind": "circle", "radius": 3.0, "center": [0.0, 0.0]},
    "paper line (y = 0)": {"kind": "line", "point": [0.0, 0.0], "heading": 0.0},
    "ellipse 3 × 2 m": {"kind": "ellipse", "a": 3.0, "b": 2.0, "center": [0.0, 0.0], "angle": 0.0},
    "rounded rectangle 5 × 4 m": {"kind": "rounded_rectangle", "width": 5.0, "height": 4.0, "radius": 1.0},
    "sine wave": {"kind": "sine", "amplitude": 1.0, "wavelength": 8.0, "periods": 2.0, "start": [-4.0, 0.0]},
    "S-curve": {"kind": "s_curve", "radius": 2.0, "lead": 2.0, "start": [-4.0, 0.0]},
}
PLOTS = [  # (title, [(field, label, colour)])  — the paper's Figs. 4-10
    ("h(p) — Fig. 4", [("h", "h", "#1f77b4")]),
    ("v_t and v_ref [m/s] — Fig. 8", [("v_t", "v_t", "#1f77b4"), ("v_ref", "v_ref", "#d62728")]),
    ("θ̃_N [rad] — Fig. 9", [("theta_N_err", "θ̃_N", "#2ca02c")]),
    ("φ0 [rad] — Fig. 5", [("phi0", "φ0", "#9467bd")]),
    ("λ̇ [rad/s] — Fig. 6", [("lam_dot", "λ̇", "#8c564b")]),
    ("‖u‖ [N m] — Fig. 10", [("u_norm", "‖u‖", "#ff7f0e")]),
]


def _box_mesh(lx, ly, lz):
    """Vertices and faces of a box centred at the origin."""
    x, y, z = lx / 2, ly / 2, lz / 2
    v = np.array([[-x, -y, -z], [x, -y, -z], [x, y, -z], [-x, y, -z],
                  [-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z]], np.float32)
    f = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.uint32)
    return v, f


def _fmt(v, unit=""):
    if not isinstance(v, float) or math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.4g}{unit}"


def safe(fn):
    """GUI callbacks never raise into viser: errors become a status message."""
    @functools.wraps(fn)
    def wrapper(self, *a, **kw):
        try:
            return fn(self, *a, **kw)
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            self.say(f"error: {type(exc).__name__}: {exc}", bad=True)
    return wrapper


class Dashboard:
    """The page of one viser server observing one robot."""

    def __init__(self, server: viser.ViserServer, obs, scenario, defaults=None, can_scale=True):
        self.server = server
        self.obs = obs
        self.sc = scenario                # the loop's scenario as last read (or the local one)
        self.defaults = defaults or scenario
        self.can_scale = can_scale
        self.lock = threading.RLock()
        self.draw = DrawState()
        self.trail = []
        self.pushes = 0                   # scene pose updates pushed (bench)
        self.plot_pushes = 0
        self._stop = threading.Event()
        self._n_links = None
        self._divergence_shown = None
        self._last_msg = ""
        self._epoch = None
        self.waiting = "waiting"          # status text until the first state (serve: "compiling kernels ...")
        self.widgets = {}                 # dotted key -> (handle, getter, convert)
        self.last_stable = scenario if analyse(scenario).ok else None
        self._debounce = {}               # dotted key -> pending Timer
        self._modals = {}                 # client id -> open confirmation
        self._build()
        self.thread = threading.Thread(target=self._render_loop, name="dashboard-render", daemon=True)

    # ------------------------------------------------------------------ layout
    def _build(self):
        s, gui = self.server, self.server.gui
        gui.configure_theme(show_share_button=False, control_width="large", dark_mode=False)
        s.scene.set_up_direction("+z")
        # a flat top-down view needs no shadows or environment map (software WebGL renders 2-3x faster)
        s.scene.configure_default_lights(enabled=True, cast_shadow=False)
        s.scene.configure_environment_map(hdri=None)
        s.initial_camera.position = (0.0, -1e-3, 7.5)
        s.initial_camera.look_at = (0.0, 0.0, 0.0)
        s.initial_camera.up = (0.0, 0.0, 1.0)
        s.scene.add_grid("/ground", width=24.0, height=24.0, plane="xy", cell_size=0.5, section_size=2.0,
                         position=(0.0, 0.0, -0.02), shadow_opacity=0.0)
        self.path_h = None
        self.preview_h = None
        self.drawn_h = None
        self.links_h = None
        self.joints_h = None
        self.trail_h = None
        self.arrow_h = s.scene.add_arrows("/mu", np.array([[[0, 0, 0.05], [0.01, 0, 0.05]]], np.float32),
                                          (230, 20, 20), shaft_radius=0.025, head_radius=0.06, head_length=0.12)
        self.status = gui.add_markdown("**snakevhc** — connecting…")
        self.alert = gui.add_markdown("", visible=False)
        self.reset_div = gui.add_button("Reset after divergence", color="red", visible=False,
                                        hint="Back to t = 0 and running, with the last gains the analysis found stable")
        self.reset_div.on_click(self._reset_after_divergence)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Sim"):
            self._build_sim()
        with tabs.add_tab("Gains"):
            self._build_params("Gains")
            self.b_defaults = gui.add_button("Paper defaults", hint="Table I/II gains, gait, friction, no noise")
            self.b_defaults.on_click(self._paper_defaults)
        with tabs.add_tab("Model"):
            self._build_params("Gait & noise")
            self._build_model()
        with tabs.add_tab("Path"):
            self._build_path()
        with tabs.add_tab("Plots"):
            self._build_plots()
        with tabs.add_tab("Analysis"):
            self.analysis_md = gui.add_markdown("")
        with tabs.add_tab("Robot"):
            self.robot_md = gui.add_markdown("")
        with tabs.add_tab("Files"):
            self._build_files()
        self.sweep_panel = sweep_panel.build(self, tabs)
        self.server.scene.on_click()(self._on_click)
        self._show_scenario(self.sc)

    def _build_sim(self):
        gui = self.server.gui
        row = gui.add_button_group("Run", ("Play", "Pause", "Step 0.1 s", "Reset"))
        row.on_click(self._on_run)
        self.scale = gui.add_dropdown("Time scale", tuple(SCALES), initial_value="1×",
                                      hint="Sim time per wall time; 'as fast as possible' never sleeps",
                                      disabled=not self.can_scale)
        self.scale.on_update(self._on_scale)
        self.estop = gui.add_button("E-STOP", color="red", hint="Latched zero torque until Reset")
        self.estop.on_click(self._on_estop)
        self.n_links = gui.add_number("N links (on reset)", self.sc.robot.N, min=2, max=200, step=1,
                                      hint="Number of links, Table I: 10 — applies on Reset")
        self.ctrl = gui.add_dropdown("Controller (on reset)", ("vhc", "pd"), initial_value=self.sc.controller,
                                     hint="VHC (57)-(63) or the PD baseline (64)-(67) — applies on Reset")

    def _build_params(self, group):
        gui = self.server.gui
        for key, label, hint, get, conv, step in PARAMS[group]:
            h = gui.add_number(label, float(round(get(self.sc), 6)), step=step, hint=hint)
            self.widgets[key] = (h, get, conv)
            h.on_update(functools.partial(self._on_param, key))

    def _build_model(self):
        gui = self.server.gui
        self.friction = {}
        for key, label, hint, get in FRICTION:
            h = gui.add_number(label, float(get(self.sc)), step=0.001, hint=hint)
            self.friction[key] = (h, get)
            h.on_update(self._on_friction)
        self.umax = gui.add_number("torque limit [N m] (0 = none)", 0.0, min=0.0, step=0.01,
                                   hint="Actuator saturation (Remark 9.1); the controller knows it (anti-windup)")
        self.umax.on_update(self._on_umax)
        self.phi0 = gui.add_dropdown("φ0 placement", ("all", "head"), initial_value=self.sc.vhc.phi0,
                                     hint="φ0 on every joint (errata, works) or on the head joint only, as (10b) prints")
        self.phi0.on_update(self._on_phi0)

    def _build_path(self):
        gui = self.server.gui
        self.preset = gui.add_dropdown("Preset", ("(choose)",) + tuple(PRESETS), initial_value="(choose)")
        self.preset.on_update(self._on_preset)
        self.draw_mode = gui.add_checkbox("Draw mode", False, hint="Click points on the ground, then Finish")
        self.draw_mode.on_update(lambda ev: self._redraw_drawing())
        g1 = gui.add_button_group("Draw", ("Undo", "Clear", "Reverse"))
        g1.on_click(self._on_draw_edit)
        g2 = gui.add_button_group("Finish", ("Closed", "Open"))
        g2.on_click(self._on_finish)
        self.apply_path = gui.add_button("Apply drawn path", disabled=True)
        self.apply_path.on_click(self._on_apply_path)
        self.draw_md = gui.add_markdown("Draw mode off.")

    def _build_plots(self):
        gui = self.server.gui
        self.window = gui.add_dropdown("Window", tuple(WINDOWS), initial_value="last 20 s")
        self.metrics_md = gui.add_markdown("P1–P4: –")
        self.plots = []
        for title, series in PLOTS:
            data = tuple(np.zeros(2) for _ in range(len(series) + 1))
            ser = (viser.uplot.Series(label="t [s]"),) + tuple(
                viser.uplot.Series(label=lab, stroke=col, width=1.5) for _, lab, col in series)
            h = gui.add_uplot(data, ser, title=title, scales={"x": viser.uplot.Scale(time=False, auto=True)},
                              aspect=2.2)
            self.plots.append((h, [f for f, _, _ in series]))

    def _build_files(self):
        gui = self.server.gui
        b = gui.add_button_group("Download run", ("CSV", "NPZ"))
        b.on_click(self._on_download)
        self.save_sc = gui.add_button("Save scenario (TOML)")
        self.save_sc.on_click(self._on_save)
        self.load_sc = gui.add_upload_button("Load scenario (TOML)", mime_type=".toml,text/plain,application/toml")
        self.load_sc.on_upload(self._on_load)
        gui.add_markdown("The run is what this page received: telemetry at the loop's publish rate.")

    # ------------------------------------------------------------------ messages
    def say(self, text, bad=False, client=None):
        """Show a message in the alert line (and as a notification to the client who acted)."""
        self._last_msg = text
        self.alert.content = ("⚠ " if bad else "✓ ") + text
        self.alert.visible = True
        if client is not None:
            try:
                client.add_notification("snakevhc", text, auto_close_seconds=6.0,
                                        color="red" if bad else "green")
            except Exception:  # noqa: BLE001
                pass

    # ------------------------------------------------------------------ params
    def _show_scenario(self, sc):
        """Set every widget from sc (callbacks see client None and do nothing)."""
        with self.lock:
            self.sc = sc
            for key, (h, get, _) in self.widgets.items():
                h.value = float(round(get(sc), 6))
            for key, (h, get) in self.friction.items():
                h.value = float(get(sc))
            self.umax.value = 0.0 if math.isinf(sc.robot.u_max) or sc.robot.u_max >= 1e299 else float(sc.robot.u_max)
            self.phi0.value = sc.vhc.phi0
            self._draw_path(sc.path)
            an = analyse(sc)
            if an.ok:
                self.last_stable = sc
            self.analysis_md.content = report_markdown(an)

    def propose(self, changes, client=None, label=""):
        """Validate, check the analysis, confirm if unstable, then send to params."""
        with self.lock:
            try:
                cand = self.sc.with_overrides(changes)
            except ScenarioError as exc:
                self.say(f"not applied: {exc}", bad=True, client=client)
                self._show_scenario(self.sc)
                return False
            an = analyse(cand)
            if not an.ok and analyse(self.sc).ok and client is not None:
                self._confirm(changes, an, client, label)
                return False
            return self._send(changes, client, label)

    def _send(self, changes, client, label):
        r = self.obs.set_params(changes)
        if r.get("ok"):
            self.say(f"applied {label or ', '.join(changes)}", client=client)
            if self.obs.scenario is not None:
                self._show_scenario(self.obs.scenario)
            return True
        self.say(f"refused by the loop: {r.get('error')}", bad=True, client=client)
        self._show_scenario(self.sc)
        return False

    def _confirm(self, changes, an, client, label):
        old = self._modals.pop(client.client_id, None)
        if old is not None:  # one question at a time: a newer edit replaces it
            old.close()
        with client.gui.add_modal("Predicted unstable") as modal:
            client.gui.add_markdown("This choice makes a loop unstable:\n\n- " + "\n- ".join(an.problems()))
            yes = client.gui.add_button("Apply anyway", color="red")
            no = client.gui.add_button("Keep the old value")

        self._modals[client.client_id] = modal

        @yes.on_click
        def _(ev):
            self._modals.pop(client.client_id, None)
            modal.close()
            self._send(changes, client, label + " (confirmed unstable)")

        @no.on_click
        def _(ev):
            self._modals.pop(client.client_id, None)
            modal.close()
            self.say("kept the old value", client=client)
            self._show_scenario(self.sc)

    def _on_param(self, key, ev):
        """Number edits apply DEBOUNCE_S after the last keystroke, so that "1.3" is not sent as "1", "1." first."""
        if ev.client is None:
            return
        with self.lock:
            old = self._debounce.pop(key, None)
            if old is not None:
                old.cancel()
            tm = threading.Timer(DEBOUNCE_S, self._apply_param, args=(key, ev.client))
            self._debounce[key] = tm
            tm.start()

    @safe
    def _apply_param(self, key, client):
        with self.lock:
            self._debounce.pop(key, None)
        h, get, conv = self.widgets[key]
        value = h.value  # the latest value the page sent (callbacks may run out of order)
        try:
            if float(value) == float(round(get(self.sc), 6)):
                return  # nothing changed
        except (TypeError, ValueError):
            pass
        try:
            val = conv(value)
        except (TypeError, ValueError):
            self.say(f"{key}: not a number", bad=True, client=client)
            self._show_scenario(self.sc)
            return
        self.propose({key: val}, client, f"{key} = {value:g}")

    @safe
    def _on_friction(self, ev):
        if ev.client is None:
            return
        ch = {"model.friction_scale": 1.0}
        for key, (h, _) in self.friction.items():
            ch[key] = float(h.value)
        self.propose(ch, ev.client, "friction")

    @safe
    def _on_umax(self, ev):
        if ev.client is None:
            return
        v = float(ev.target.value)
        u = INF_WIRE if v == 0.0 else v
        self.propose({"robot.u_max": u, "vhc.u_max": u}, ev.client, f"torque limit = {v:g} N m" if v else "no torque limit")

    @safe
    def _on_phi0(self, ev):
        if ev.client is None:
            return
        self.propose({"vhc.phi0": ev.target.value}, ev.client, f"φ0 on {ev.target.value} joints")

    @safe
    def _paper_defaults(self, ev):
        d = self.defaults
        ch = {"gains": {}, "gait": {}, "speed_rule": {}, "vhc": {}, "noise": {},
              "model": {"friction_scale": 1.0, "c_t": d.robot.c_t, "c_n": d.robot.c_n},
              "robot.c_t": 0.5, "robot.c_n": 3.0, "robot.u_max": INF_WIRE}
        self.propose(ch, ev.client, "paper defaults (Table I/II)")

    # ------------------------------------------------------------------ sim controls
    @safe
    def _on_run(self, ev):
        what = ev.target.value
        if what == "Play":
            sc = SCALES.get(self.scale.value, 1.0)
            self.obs.event("resume", scale=sc) if self.can_scale else self.obs.event("resume")
        elif what == "Pause":
            self.obs.event("pause")
        elif what.startswith("Step"):
            self.obs.event("step", n=max(1, int(round(0.1 / self.sc.control_period))))
        elif what == "Reset":
            self._reset(ev)

    def _reset(self, ev):
        ch = {}
        N = int(self.n_links.value)
        if N != self.sc.robot.N:
            ch["robot.N"] = N
        if self.ctrl.value != self.sc.controller:
            ch["controller"] = self.ctrl.value
        if ch:
            try:
                self.sc.with_overrides(ch)
            except ScenarioError as exc:
                self.say(f"reset refused: {exc}", bad=True, client=ev.client)
                return
        with self.lock:
            self.trail.clear()
            self._divergence_shown = None
        self.obs.event("reset", set=ch) if ch else self.obs.event("reset")
        self.say("reset" + (f" with {ch}" if ch else ""), client=ev.client)
        threading.Timer(0.5, self._resync).start()

    @safe
    def _reset_after_divergence(self, ev):
        good = self.last_stable
        if good is not None and not analyse(self.sc).ok:
            r = self.obs.set_params({k: good.raw.get(k, {}) for k in ("gains", "gait", "vhc")})
            if r.get("ok"):
                self.say("restored the last stable gains", client=ev.client)
        with self.lock:
            self.trail.clear()
        self.obs.event("reset", paused=False)
        self.reset_div.visible = False
        threading.Timer(0.5, self._resync).start()

    @safe
    def _on_scale(self, ev):
        if ev.client is None:
            return
        st = self.obs.state
        if st is not None and not st.flags & wire.PAUSED:
            self.obs.event("resume", scale=SCALES[ev.target.value])

    @safe
    def _on_estop(self, ev):
        self.obs.event("estop")
        self.say("E-STOP sent: zero torque until Reset", bad=True, client=ev.client)

    def _resync(self):
        try:
            r = self.obs.get_params()
            if r.get("ok") and self.obs.scenario is not None:
                self._show_scenario(self.obs.scenario)
                self.n_links.value = self.obs.scenario.robot.N
                self.ctrl.value = self.obs.scenario.controller
        except Exception:  # noqa: BLE001
            traceback.print_exc()

    # ------------------------------------------------------------------ path
    @safe
    def _on_preset(self, ev):
        if ev.client is None or ev.target.value not in PRESETS:
            return
        self.propose({"path": dict(PRESETS[ev.target.value])}, ev.client, f"path: {ev.target.value}")

    @safe
    def _on_click(self, ev):
        if not self.draw_mode.value:
            return
        hit = ground_hit(ev.ray_origin, ev.ray_direction)
        if hit is None:
            return
        with self.lock:
            self.draw.add(hit)
            self.apply_path.disabled = True
        self._redraw_drawing()

    @safe
    def _on_draw_edit(self, ev):
        with self.lock:
            {"Undo": self.draw.undo, "Clear": self.draw.clear, "Reverse": self.draw.reverse}[ev.target.value]()
            self.apply_path.disabled = self.draw.preview is None
        self._redraw_drawing()

    @safe
    def _on_finish(self, ev):
        with self.lock:
            ok, msg = self.draw.finish(ev.target.value == "Closed")
            self.apply_path.disabled = not ok
        self.say(msg, bad=not ok, client=ev.client)
        self._redraw_drawing()

    @safe
    def _on_apply_path(self, ev):
        with self.lock:
            table = self.draw.path_table()
        if table is None:
            self.say("nothing to apply: finish the drawing first", bad=True, client=ev.client)
            return
        if self.propose({"path": table}, ev.client, f"drawn path ({len(table['points'])} points)"):
            with self.lock:
                self.draw.clear()
                self.apply_path.disabled = True
                self.draw_mode.value = False
            self._redraw_drawing()

    def _redraw_drawing(self):
        s = self.server.scene
        with self.lock:
            P = np.array(self.draw.points, float).reshape(-1, 2)
            prev = self.draw.preview
            msg = self.draw.message
        if self.drawn_h is not None:
            self.drawn_h.remove()
            self.drawn_h = None
        if self.preview_h is not None:
            self.preview_h.remove()
            self.preview_h = None
        if len(P):
            pts = np.c_[P, np.full(len(P), 0.03)].astype(np.float32)
            self.drawn_h = s.add_point_cloud("/draw/points", pts, (30, 30, 30), point_size=0.08,
                                             point_shape="circle")
        if prev is not None:
            self.preview_h = s.add_line_segments("/draw/preview", _segments(prev.sample(600), 0.025),
                                                 (255, 140, 0), thickness=0.035)
        state = "on — click the ground" if self.draw_mode.value else "off"
        self.draw_md.content = f"Draw mode {state}; {len(P)} points. {msg}"

    def _draw_path(self, path):
        try:
            S = path.sample(800)
        except Exception:  # noqa: BLE001
            return
        if self.path_h is not None:
            self.path_h.remove()
        self.path_h = self.server.scene.add_line_segments("/path", _segments(S, 0.005), (40, 90, 200),
                                                          thickness=0.025)

    # ------------------------------------------------------------------ files
    @safe
    def _on_download(self, ev):
        H = self.obs.history()
        if ev.target.value == "CSV":
            buf = io.StringIO()
            np.savetxt(buf, H, delimiter=",", header=",".join(HIST_FIELDS), comments="", fmt="%.9g")
            ev.client.send_file_download("snakevhc-run.csv", buf.getvalue().encode(), save_immediately=True)
        else:
            buf = io.BytesIO()
            np.savez_compressed(buf, **{k: H[:, i] for i, k in enumerate(HIST_FIELDS)},
                                scenario=np.array(self.sc.to_toml()))
            ev.client.send_file_download("snakevhc-run.npz", buf.getvalue(), save_immediately=True)
        self.say(f"sent {len(H)} rows as {ev.target.value}", client=ev.client)

    @safe
    def _on_save(self, ev):
        ev.client.send_file_download(f"{self.sc.name}.toml", self.sc.to_toml().encode(), save_immediately=True)

    @safe
    def _on_load(self, ev):
        f = ev.target.value
        try:
            raw = tomllib.loads(f.content.decode("utf-8"))
            sc = from_dict(raw)
        except (UnicodeDecodeError, tomllib.TOMLDecodeError, ScenarioError) as exc:
            self.say(f"{f.name}: not loaded: {exc}", bad=True, client=ev.client)
            return
        live = {k: raw.get(k, {}) for k in SETTABLE if k != "model"}
        live["model"] = raw.get("model", {})
        r = self.obs.set_params(live)
        if not r.get("ok"):
            self.say(f"{f.name}: refused by the loop: {r.get('error')}", bad=True, client=ev.client)
            return
        ch = {"robot": raw.get("robot", {}), "initial": raw.get("initial", {}), "controller": sc.controller}
        self.n_links.value = sc.robot.N
        self.ctrl.value = sc.controller
        self.obs.event("reset", set=ch)
        self.say(f"loaded {f.name} ({sc.name}) and reset", client=ev.client)
        threading.Timer(0.5, self._resync).start()

    # ------------------------------------------------------------------ rendering
    def start(self):
        self.thread.start()

    def stop(self):
        self._stop.set()
        self.thread.join(timeout=2)

    def _render_loop(self):
        next_plot = next_status = next_sync = 0.0
        dt = 1.0 / SCENE_HZ
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self._push_scene()
                if t0 >= next_plot:
                    self._push_plots()
                    next_plot = t0 + 1.0 / PLOT_HZ
                if t0 >= next_status:
                    self._push_status()
                    next_status = t0 + 0.5
                if t0 >= next_sync:
                    next_sync = t0 + 3.0
                    threading.Thread(target=self._sync_from_loop, daemon=True).start()
            except Exception:  # noqa: BLE001 - keep rendering
                traceback.print_exc()
                time.sleep(0.5)
            self._stop.wait(max(0.0, dt - (time.perf_counter() - t0)))

    def _sync_from_loop(self):
        """Pick up changes made by other observers (other dashboards, scripts)."""
        r = self.obs.get_params(timeout=1.5)
        if r.get("ok") and self.obs.scenario is not None:
            new = self.obs.scenario
            if new.raw != self.sc.raw:
                self._show_scenario(new)

    def _push_scene(self):
        st = self.obs.state
        if st is None:
            return
        sc = self.sc
        N = st.n_joints + 1
        pose = self.obs.pose(sc.robot.l)
        if pose is None:
            return
        th, p, t, flags = pose
        if st.epoch != self._epoch:
            self._epoch = st.epoch
            self.trail.clear()
        X, Y = link_positions(th, p, sc.robot.l)
        pos = np.c_[X, Y, np.full(N, 0.02)].astype(np.float32)
        wxyz = np.c_[np.cos(th / 2), np.zeros(N), np.zeros(N), np.sin(th / 2)].astype(np.float32)
        ends = np.c_[X + sc.robot.l * np.cos(th), Y + sc.robot.l * np.sin(th)]
        joints = np.c_[ends[:-1], np.full(N - 1, 0.045)].astype(np.float32)
        if not self.trail or math.dist(self.trail[-1], p) > 0.01:
            self.trail.append((float(p[0]), float(p[1])))
            if len(self.trail) > TRAIL_MAX:
                del self.trail[: len(self.trail) - TRAIL_MAX]
        tele = self.obs.tele
        with self.server.atomic():
            if self._n_links != N:
                self._make_links(N, sc.robot.l)
            self.links_h.batched_positions = pos
            self.links_h.batched_wxyzs = wxyz
            self.joints_h.points = joints
            if tele is not None and math.isfinite(tele.values["theta_ref"]) and math.isfinite(tele.values["v_ref"]):
                a = tele.values["theta_ref"]
                L = min(3.0, 10.0 * abs(tele.values["v_ref"]))  # the distance mu would cover in 10 s
                self.arrow_h.points = np.array([[[p[0], p[1], 0.06],
                                                 [p[0] + L * math.cos(a), p[1] + L * math.sin(a), 0.06]]], np.float32)
            if self.pushes % 6 == 0 and len(self.trail) > 1:
                seg = _segments(np.array(self.trail), 0.01)
                if self.trail_h is None:
                    self.trail_h = self.server.scene.add_line_segments("/trail", seg, (120, 120, 120), thickness=0.012)
                else:
                    self.trail_h.points = seg
        self.pushes += 1

    def _make_links(self, N, l):
        s = self.server.scene
        for h in (self.links_h, self.joints_h):
            if h is not None:
                h.remove()
        v, f = _box_mesh(2 * l * 0.92, 0.07, 0.04)
        col = np.tile(np.array([[70, 170, 90]], np.uint8), (N, 1))
        col[-1] = (220, 50, 50)  # the head (link N)
        self.links_h = s.add_batched_meshes_simple("/snake/links", v, f, np.tile([[1.0, 0, 0, 0]], (N, 1)),
                                                   np.zeros((N, 3)), batched_colors=col, lod="off",
                                                   cast_shadow=False, receive_shadow=False, material="toon3")
        self.joints_h = s.add_point_cloud("/snake/joints", np.zeros((max(N - 1, 1), 3), np.float32), (20, 20, 20),
                                          point_size=0.025, point_shape="circle")
        self._n_links = N

    def _push_plots(self):
        H = self.obs.history()
        if len(H) < 2:
            return
        t = H[:, 0]
        win = WINDOWS.get(self.window.value, 20.0)
        if math.isfinite(win):
            k = int(np.searchsorted(t, t[-1] - win))
            H = H[k:]
            x = H[:, 0] - t[-1]
        else:
            x = H[:, 0]
        if len(H) > 2000:
            idx = np.linspace(0, len(H) - 1, 2000).astype(int)
            H, x = H[idx], x[idx]
        col = {k: i for i, k in enumerate(HIST_FIELDS)}
        with self.server.atomic():
            for h, fields in self.plots:
                h.data = (x.astype(np.float64),) + tuple(np.nan_to_num(H[:, col[f]], nan=0.0) for f in fields)
        last = self.obs.tele
        if last is not None:
            v = last.values
            self.metrics_md.content = (f"Live metrics (section IX; window from t = {self.sc.window_start or 0:g} s or "
                                       f"the second half): **P1** {_fmt(v['P1'])} · **P2** {_fmt(v['P2'], ' s')} · "
                                       f"**P3** {_fmt(v['P3'], ' N m')} · **P4** {_fmt(v['P4'], ' N m')}")
        self.plot_pushes += 1

    def _push_status(self):
        obs = self.obs
        st, wall, tele = obs.latest()
        age = time.perf_counter() - wall if st is not None else math.inf
        flags = wire.flag_names(st.flags) if st is not None else []
        alive = obs.alive
        link = "linked" if (alive["plant"] and age < 2.0) else ("no state for %.1f s" % age if st else self.waiting)
        mode = "paused" if "paused" in flags else "running"
        if "estop" in flags:
            mode = "E-STOPPED"
        t = st.t if st is not None else math.nan
        self.status.content = (f"**robot `{obs.keys.robot}`** · {link} · t = {_fmt(t, ' s')} · {mode}"
                               + (f" · h = {_fmt(tele.values['h'])}" if tele else ""))
        lat = tele.values.get("latency", math.nan) if tele else math.nan
        self.robot_md.content = "\n".join([
            f"- robot: `{obs.keys.robot}` (keys `snakevhc/{obs.keys.robot}/…`)",
            f"- plant alive: {'yes' if alive['plant'] else 'no'} · controller alive: "
            f"{'yes' if alive['controller'] else 'no'} (Zenoh liveliness)",
            f"- last state {_fmt(age * 1e3, ' ms')} ago · {obs.n_state} states, {obs.n_tele} telemetry, "
            f"{obs.bad} malformed",
            f"- controller latency: {_fmt(lat * 1e3 if math.isfinite(lat) else lat, ' ms')}",
            f"- watchdog: {'TRIPPED' if 'watchdog' in flags else 'ok'} · e-stop: "
            f"{'LATCHED' if 'estop' in flags else 'off'} · saturated: {'yes' if 'saturated' in flags else 'no'}",
            f"- flags: {', '.join(flags) or '–'}",
        ])
        self._check_divergence(st, tele)

    def _check_divergence(self, st, tele):
        """A diverging run: pause it, say why and when, offer a one-click reset."""
        if st is None:
            return
        lim = self.sc.limits
        code = None
        if st.flags & wire.DIVERGED:
            code = STATUS_NONFINITE
        if tele is not None and tele.epoch == st.epoch:  # telemetry of this run, not of the one before a reset
            v = tele.values
            if not math.isfinite(v["lam_dot"]) or abs(v["lam_dot"]) > lim.lam_dot_max:
                code = STATUS_LAMDOT
            elif not math.isfinite(v["phi0"]) or abs(v["phi0"]) > lim.phi0_max:
                code = STATUS_PHI0
        if code is None:
            if self._divergence_shown is not None:
                self._divergence_shown = None
                self.reset_div.visible = False
            return
        key = (st.epoch, code)
        if self._divergence_shown == key:
            return
        self._divergence_shown = key
        if not st.flags & wire.PAUSED:
            self.obs.event("pause")
        why = STATUS_TEXT[code]
        hint = analyse(self.sc).problems()
        self.say(f"run diverged at t = {st.t:.3f} s: {why}; paused."
                 + (f" The analysis predicted it: {'; '.join(hint)}." if hint else "")
                 + " Press 'Reset after divergence'.", bad=True)
        self.reset_div.visible = True


def _segments(P, z):
    """(n-1, 2, 3) line segments through the points P (n, 2) at height z."""
    P = np.asarray(P, float)
    Q = np.c_[P, np.full(len(P), z)]
    return np.stack([Q[:-1], Q[1:]], axis=1).astype(np.float32)

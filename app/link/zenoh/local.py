"""The local live loop: Simulation at a time scale, seen and steered only through Zenoh.

It publishes ``state`` (the noise-free measurement of the simulated robot) and
``telemetry`` (schema-1 fields, live P1-P4) at up to ``publish_hz``, serves ``params``
(ParamsService, plus the plant's [robot] section except N), obeys ``events``
(pause, resume [scale], step [n], reset [set], estop) and declares both liveliness tokens,
so any observer - the dashboard here or elsewhere - treats it like a remote robot.
Run it as its own process: ``python -m snakevhc.app.link.zenoh.local --listen ENDPOINT``.
"""
from __future__ import annotations

import argparse
import collections
import math
import os
import signal
import sys
import threading
import time

import numpy as np

from snakevhc.app.link import wire
from snakevhc.app.link.params import SETTABLE, ParamsService
from snakevhc.app.link.zenoh.session import add_session_args, session_from_args
from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.runtime.status import STATUS_OK, STATUS_TEXT
from snakevhc.app.scenario import ScenarioError, load_scenario
from snakevhc.control.metrics import compute_metrics
from snakevhc.sim.sensors import measure_np

MAX_SCALE = 1000.0
FAST = 0.0  # scale 0 means "as fast as possible"
CHUNK_WALL_S = 0.004  # the loop returns to Python (events, publishing) at least this often
MAX_STEP_EVENT = 100_000
KEEP_EVERY = 10  # periods per kept row for the live metrics


def scale_value(v) -> float:
    """A valid time scale: 0 (as fast as possible) or in [0.01, MAX_SCALE]."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"scale must be a finite number, got {v!r}")
    v = float(v)
    if v != FAST and not 0.01 <= v <= MAX_SCALE:
        raise ValueError(f"scale must be 0 (as fast as possible) or in [0.01, {MAX_SCALE:g}], got {v!r}")
    return v


class LiveLoop:
    """Simulation in real time x scale, publishing and obeying over a Zenoh session."""

    def __init__(self, session, robot: str, scenario, scale: float = 1.0, publish_hz: float = 60.0,
                 paused: bool = False):
        self.session = session
        self.keys = wire.keys(robot)
        self.sim = Simulation(scenario)
        self.base = scenario  # the scenario without the e-stop's torque cut
        self.scale = scale_value(scale)
        self.publish_dt = 1.0 / max(1.0, min(float(publish_hz), 1000.0))
        self.paused = paused
        self.estop = False
        self.epoch = int.from_bytes(os.urandom(4), "little")
        self.seq = 0
        self._lock = threading.Lock()
        self._pending = None  # scenario waiting to be applied between chunks
        self._events = collections.deque(maxlen=256)
        self._stop = threading.Event()
        self.periods_run = 0
        self.compute_s = 0.0
        self._reset_history()
        self.params = ParamsService(self._get_scenario, self._apply_scenario, settable=SETTABLE + ("robot",))
        self.pub_state = session.declare_publisher(self.keys.state)
        self.pub_tele = session.declare_publisher(self.keys.telemetry)
        self.q_params = session.declare_queryable(self.keys.params, self._on_query)
        self.sub_events = session.declare_subscriber(self.keys.events, self._on_event)
        self.tokens = [session.liveliness().declare_token(self.keys.alive_plant),
                       session.liveliness().declare_token(self.keys.alive_controller)]

    # ---- Zenoh callbacks: copy and return
    def _on_query(self, query):
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(self.keys.params, self.params.handle(payload))
        except Exception as exc:  # noqa: BLE001 - a bad query never stops the loop
            print(f"snakevhc live: params query failed: {exc}", file=sys.stderr)

    def _on_event(self, sample):
        try:
            self._events.append(wire.decode_event(sample.payload.to_bytes()))
        except wire.WireError as exc:
            print(f"snakevhc live: ignored event: {exc}", file=sys.stderr)

    def _get_scenario(self):
        with self._lock:
            return self._pending or self.base

    def _apply_scenario(self, sc):
        cur = self.base
        if sc.robot.N != cur.robot.N or sc.control_period != cur.control_period:
            raise ValueError("robot.N and control_period apply on reset only (send a reset event with set)")
        with self._lock:
            self._pending = sc

    # ---- the loop
    def _reset_history(self):
        self.hist = []  # chunks of kept rows [t, h, u_norm, u_absmax]
        self.p3 = 0.0
        self.metrics = dict(P1=math.nan, P2=math.nan, P3=math.nan, P4=math.nan)
        self._next_metrics = 0.0

    def _install(self, sc):
        self.base = sc
        self.sim.update(self._estop_sc(sc) if self.estop else sc)

    @staticmethod
    def _estop_sc(sc):
        return sc.with_overrides({"robot.u_max": 1e-12})  # zero torque: the snake coasts to rest

    def _handle_event(self, ev):
        name = ev["event"]
        if name == "pause":
            self.paused = True
        elif name == "resume":
            if "scale" in ev:
                try:
                    self.scale = scale_value(ev["scale"])
                except ValueError as exc:
                    print(f"snakevhc live: {exc}", file=sys.stderr)
            if not self.estop and self.sim.status == STATUS_OK:
                self.paused = False
            self._anchor()
        elif name == "estop":
            if not self.estop:
                self.estop = True
                self.sim.update(self._estop_sc(self.base))
        elif name == "step":
            n = ev.get("n", 1)
            if isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_STEP_EVENT:
                self.paused = True
                self._run(n)
        elif name == "reset":
            with self._lock:  # parameters accepted just before the reset apply to the new run
                sc, self._pending = self._pending or self.base, None
            if isinstance(ev.get("set"), dict) and ev["set"]:
                try:
                    sc = sc.with_overrides(ev["set"])
                except ScenarioError as exc:
                    print(f"snakevhc live: reset refused: {exc}", file=sys.stderr)
                    if sc is not self.base:
                        self._install(sc)
                    return
            self.estop = False
            self.base = sc
            self.sim.reset(sc)
            self.last = None
            self.epoch = int.from_bytes(os.urandom(4), "little")
            self.seq = 0
            self._reset_history()
            if "paused" in ev:
                self.paused = bool(ev["paused"])
            self._anchor()

    def _anchor(self):
        self.t_wall0 = time.perf_counter()
        self.k0 = self.sim.k

    def _run(self, n):
        t0 = time.perf_counter()
        rec = self.sim.advance(n)
        self.compute_s += time.perf_counter() - t0
        self.periods_run += len(rec)
        if len(rec):
            self.last = rec[-1]
            kept = rec[::KEEP_EVERY][:, [REC["t"], REC["h"], REC["u_norm"], REC["u_absmax"]]]
            self.hist.append(kept.copy())
            self.p3 = max(self.p3, float(np.max(rec[:, REC["u_absmax"]])))
        if self.sim.status != STATUS_OK:
            self.paused = True
            print(f"snakevhc live: diverged at t = {self.sim.t:.3f} s: {STATUS_TEXT[self.sim.status]}",
                  file=sys.stderr)
        return len(rec)

    def _update_metrics(self):
        if not self.hist:
            return
        H = np.concatenate(self.hist)
        self.hist = [H]
        m = compute_metrics(H[:, 0], H[:, 1], H[:, 2], H[:, 3], np.zeros(len(H)), self.base.window_start)
        self.metrics = dict(P1=m.P1, P2=m.P2, P3=self.p3, P4=m.P4)

    def publish(self):
        """Send one state and one telemetry message describing the loop now."""
        sim, sc = self.sim, self.sim.scenario
        flags = wire.HAS_RATES
        if self.paused:
            flags |= wire.PAUSED
        if self.estop:
            flags |= wire.ESTOP
        if sim.status != STATUS_OK:
            flags |= wire.DIVERGED
        r = getattr(self, "last", None)
        if r is not None and r[REC["saturated"]] > 0:
            flags |= wire.SATURATED
        if np.all(np.isfinite(sim.x)):
            self._y = measure_np(sim.N, sc.robot.l, sim.x)
        y = getattr(self, "_y", None)
        self.seq += 1
        if y is not None:
            msg = wire.state_from_measurement(self.seq, sim.t, sim.N, y, flags, True, self.epoch)
            self.pub_state.put(wire.encode_state(msg))
        if r is not None:
            vals = {k: float(r[REC[k]]) for k in ("theta_ref", "v_ref", "h", "lam", "lam_dot", "phi0", "phi0_dot",
                                                   "theta_N_err", "v_t", "u_norm", "u_absmax", "u_lam", "u_phi0",
                                                   "shape_err", "saturated", "end_passed", "px", "py", "theta_N")}
            vals.update(self.metrics)
            vals["state_seq"] = float(self.seq)
            tm = wire.TelemetryMsg(seq=self.seq, t=float(r[REC["t"]]), values=vals, epoch=self.epoch)
            self.pub_tele.put(wire.encode_telemetry(tm))

    def run(self):
        """Loop until stop(): periods to track wall time x scale, events between chunks."""
        self._anchor()
        next_pub = 0.0
        T = self.sim.scenario.control_period
        while not self._stop.is_set():
            while self._events:
                self._handle_event(self._events.popleft())
            with self._lock:
                pending, self._pending = self._pending, None
            if pending is not None:
                self._install(pending)
            now = time.perf_counter()
            if not self.paused:
                if self.scale == FAST:
                    n = max(1, int(CHUNK_WALL_S / max(self._cost(), 1e-7)))
                else:
                    target = self.k0 + int((now - self.t_wall0) * self.scale / T)
                    n = target - self.sim.k
                    cap = max(1, int(CHUNK_WALL_S / max(self._cost(), 1e-7)))
                    if n > 20 * cap:  # fell far behind (slow machine): do not try to catch up
                        self._anchor()
                        n = cap
                    n = min(n, cap)
                if n > 0:
                    self._run(n)
            now = time.perf_counter()
            if now >= next_pub:
                if now >= self._next_metrics:
                    self._update_metrics()
                    self._next_metrics = now + 0.5
                self.publish()
                next_pub = now + self.publish_dt
            if self.paused:
                time.sleep(0.01)
            elif self.scale != FAST:
                wait = self.t_wall0 + (self.sim.k - self.k0 + 1) * T / self.scale - time.perf_counter()
                time.sleep(min(max(wait, 0.0), 0.01, max(next_pub - time.perf_counter(), 0.0)) or 0.0002)
            else:
                time.sleep(0)  # let the Zenoh threads in

    def _cost(self):
        return self.compute_s / self.periods_run if self.periods_run > 100 else 2e-5

    def stop(self):
        self._stop.set()

    def close(self):
        for h in [self.pub_state, self.pub_tele, self.q_params, self.sub_events, *self.tokens]:
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001
                pass


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m snakevhc.app.link.zenoh.local",
                                 description="the dashboard's local live loop (a simulated robot + controller)")
    ap.add_argument("--robot", default="sim")
    ap.add_argument("--scenario", default="paper-circle")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--scale", type=float, default=1.0, help="time scale (0: as fast as possible)")
    ap.add_argument("--publish-hz", type=float, default=60.0)
    ap.add_argument("--paused", action="store_true")
    add_session_args(ap, role="plant")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
        scale_value(args.scale)
    except (ScenarioError, ValueError) as exc:
        print(f"snakevhc live: error: {exc}", file=sys.stderr)
        return 2
    session = session_from_args(args)
    loop = LiveLoop(session, args.robot, sc, args.scale, args.publish_hz, args.paused)
    signal.signal(signal.SIGTERM, lambda *_: loop.stop())
    try:
        loop.run()
    except KeyboardInterrupt:
        pass
    finally:
        loop.close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

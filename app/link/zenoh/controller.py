"""The controller node: answers each new state with torques, over the wire protocol.

It estimates rates (filtered derivative) when the robot sends none, never steps twice on
one state, stops commanding when the state is stale, serves `params` and publishes
`telemetry` with the running metrics P1-P4.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import zenoh

from snakevhc.app.link import wire
from snakevhc.app.link.params import ParamsService
from snakevhc.app.link.zenoh.plant import DEFAULT_STALE, LAT_RING, LinkStats, _log, _new_epoch, _Node, _publisher
from snakevhc.control.controller import Controller
from snakevhc.control.rate_estimator import RateFilter, fill_rates
from snakevhc.sim.plant import Plant


class _State:
    """A decoded state message as the controller uses it."""

    __slots__ = ("seq", "t", "flags", "epoch", "y", "has_rates")

    def __init__(self, seq, t, flags, epoch, y, has_rates):
        self.seq, self.t, self.flags, self.epoch, self.y, self.has_rates = seq, t, flags, epoch, y, has_rates


def update_controller(ctrl: Controller, sc) -> None:
    """Swap parameters of a running Controller keeping its compensator state."""
    ctrl.update(sc)


class RunningMetrics:
    """P1-P4 so far (section IX): P1/P4 RMS over t >= window_start (all t if None), P2 last exit of |h0|/3, P3 max |u|."""

    def __init__(self, window_start):
        self.ws = window_start
        self.h0 = None
        self.n = 0
        self.sh = 0.0
        self.su = 0.0
        self.p2 = 0.0
        self.p3 = 0.0
        self.outside = False

    def add(self, t, h, u):
        if self.h0 is None:
            self.h0 = abs(h)
        un = float(np.dot(u, u))
        self.p3 = max(self.p3, float(np.max(np.abs(u))) if len(u) else 0.0)
        if abs(h) > self.h0 / 3.0:
            self.outside, self.p2 = True, math.inf
        elif self.outside:
            self.outside, self.p2 = False, t
        if self.ws is None or t >= self.ws:
            self.n += 1
            self.sh += h * h
            self.su += un

    def values(self):
        if not self.n:
            return dict(P1=math.nan, P2=self.p2, P3=self.p3, P4=math.nan)
        return dict(P1=math.sqrt(self.sh / self.n), P2=self.p2, P3=self.p3, P4=math.sqrt(self.su / self.n))


class ControllerNode(_Node):
    """The controller on the wire (see the module docstring)."""

    def __init__(self, scenario, session, robot="sim", stale=DEFAULT_STALE, telemetry_every=10,
                 rate_filter: RateFilter | None = None, quiet=False, record=None, report_every=5.0):
        super().__init__(session, robot)
        self.sc = scenario
        self.N = scenario.robot.N
        self.ctrl = Controller(scenario)
        warm = Controller(scenario)  # load the compiled kernels before the first state arrives
        warm.step(Plant(scenario).measure(), 0.0)
        self.stale = float(stale)
        self.telemetry_every = max(1, int(telemetry_every))
        self.rate_filter = rate_filter or RateFilter(n_angles=self.N)
        self.rate_state = None
        self.quiet = quiet
        self.record_path = record
        self.report_every = report_every
        self.epoch = _new_epoch()
        self.seq = 0
        self.tseq = 0
        self.stats = LinkStats()
        self.lock = threading.Lock()
        self.pending_sc = None
        self.state_epoch = None
        self.state_seq = -1
        self.last_state_wall = None
        self.is_stale = False
        self.last_cmd = None
        self.last_tele = {}
        self.metrics = RunningMetrics(scenario.window_start)
        self.params = ParamsService(lambda: self._current_sc(), self._apply_sc)
        self.cmd_pub = _publisher(session, self.keys.cmd)
        self.tele_pub = session.declare_publisher(self.keys.telemetry, congestion_control=zenoh.CongestionControl.DROP)
        self.events_pub = session.declare_publisher(self.keys.events)
        self.state_sub = session.declare_subscriber(self.keys.state, zenoh.handlers.FifoChannel(256))
        self.ev_sub = session.declare_subscriber(self.keys.events, self._on_event)
        self.queryable = session.declare_queryable(self.keys.params, self._on_query)
        self.token = session.liveliness().declare_token(self.keys.alive_controller)
        self.plant_watch = session.liveliness().declare_subscriber(self.keys.alive_plant, self._on_alive, history=True)

    def say(self, msg):
        if not self.quiet:
            _log(f"controller[{self.keys.robot}]: {msg}")

    def _current_sc(self):
        with self.lock:
            return self.pending_sc or self.sc

    def _apply_sc(self, sc):
        if sc.robot.N != self.N or sc.control_period != self.sc.control_period:
            raise ValueError("robot.N and control_period cannot change while running")
        old = self._current_sc()
        with self.lock:
            self.pending_sc = sc
        if sc.noise != old.noise:  # sensor noise lives on the (simulated) robot: forward the [noise] table
            self.events_pub.put(wire.encode_event("set", values={"noise": dict(sc.raw.get("noise", {}))}))

    def _on_query(self, query):
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(query.key_expr, self.params.handle(payload))
        except Exception as exc:  # never let a query take the node down
            self.say(f"params query failed: {exc}")

    def _on_event(self, sample):
        try:
            ev = wire.decode_event(sample.payload.to_bytes())
        except wire.WireError:
            return
        if ev["event"] == "reset":
            self.say("reset event: controller restarts with the robot")

    def _on_alive(self, sample):
        self.say("plant " + ("present" if sample.kind == zenoh.SampleKind.PUT else "gone (liveliness lost)"))

    def loop(self):
        mon = threading.Thread(target=self._monitor, daemon=True)
        mon.start()
        self.say(f"running {self.sc.name} ({self.sc.controller}), stale after {self.stale * 1e3:.0f} ms")
        recv, try_recv = self.state_sub.recv, self.state_sub.try_recv
        last_report = time.perf_counter()
        while not self.stop.is_set():
            sample = recv()
            t_rx = time.perf_counter()
            m = self.parse_state(sample)
            nxt = try_recv()
            while nxt is not None:  # keep only the newest valid state; every one is checked
                m2 = self.parse_state(nxt)
                if m2 is not None:
                    if m is not None:
                        self.stats.stale += 1
                    m = m2
                nxt = try_recv()
            if m is not None:
                self.handle_state(m, t_rx)
            if self.report_every and t_rx - last_report > self.report_every:
                last_report = t_rx
                s = self.stats.summary()
                self.say(f"compute p50 {s['latency_ms_p50']:.3f} ms p99 {s['latency_ms_p99']:.3f} ms, "
                         f"lost {s['missed']}, bad {s['bad']}, dup {s['duplicate']}, stale {s['stale']}")

    def parse_state(self, sample):
        """The decoded state, or None (dropped and counted) if it is malformed."""
        try:
            m = _State(*wire.decode_state_y(sample.payload.to_bytes()))
            if len(m.y) != 2 * self.N + 4:
                raise wire.WireError(f"state has {len(m.y) // 2 - 3} joints, controller expects {self.N - 1}")
            return m
        except wire.WireError as exc:
            self.stats.bad += 1
            if self.stats.bad <= 5 or self.stats.bad % 1000 == 0:
                self.say(f"dropped bad state ({self.stats.bad} so far): {exc}")
            return None

    def handle_state(self, m, t_rx):
        """Answer a valid state with a command (once per state sequence number)."""
        if m.epoch != self.state_epoch:
            if self.state_epoch is not None:
                self.say("new robot run (epoch changed): controller state reset")
            sc = self._current_sc()
            with self.lock:
                self.sc, self.pending_sc = sc, None
            self.ctrl = Controller(sc)
            self.rate_state = None
            self.metrics = RunningMetrics(sc.window_start)
            self.state_epoch, self.state_seq, self.last_cmd = m.epoch, -1, None
        if m.seq == self.state_seq and self.last_cmd is not None:
            self.stats.duplicate += 1  # a re-sent state: answer it again, never step twice
            self.cmd_pub.put(self.last_cmd)
            return
        if m.seq <= self.state_seq:
            self.stats.stale += 1
            return
        if self.state_seq >= 0 and m.seq > self.state_seq + 1:
            self.stats.missed += m.seq - self.state_seq - 1  # states lost on the way
        self.state_seq = m.seq
        if self.is_stale:
            self.say(f"state link recovered after {t_rx - (self.last_state_wall or t_rx):.3f} s; commanding again")
            self.is_stale = False
        self.last_state_wall = t_rx
        with self.lock:
            new_sc, self.pending_sc = self.pending_sc, None
        if new_sc is not None:
            try:
                update_controller(self.ctrl, new_sc)
                self.sc = new_sc
            except ValueError as exc:
                self.say(f"parameter update refused: {exc}")
        y, has_rates = m.y, m.has_rates
        if not has_rates:
            self.rate_state = fill_rates(self.rate_filter, self.rate_state, m.t, y, self.N)
        u, tele = self.ctrl.step(y, m.t)
        self.seq += 1
        flags = 0 if has_rates else wire.CTRL_ESTIMATED_RATES
        buf = wire.encode_cmd(wire.CmdMsg(self.seq, m.seq, time.time(), u, flags=flags, epoch=self.epoch))
        self.cmd_pub.put(buf)
        self.last_cmd = buf
        dt = time.perf_counter() - t_rx
        self.stats.add_latency(dt)
        self.stats.periods += 1
        if dt > self.sc.control_period:
            self.stats.missed += 1
        self.metrics.add(m.t, tele["h"], u)
        if self.seq % self.telemetry_every == 0:
            self.publish_telemetry(m, tele, u, has_rates, dt)

    def publish_telemetry(self, m, tele, u, has_rates, latency, stale=False):
        v = dict(tele)
        v.update(u_norm=float(np.linalg.norm(u)), u_absmax=float(np.max(np.abs(u))), px=float(self.ctrl.p[0]),
                 py=float(self.ctrl.p[1]), theta_N=float(m.y[self.N - 1]) if m is not None else math.nan,
                 state_seq=float(self.state_seq), state_age=0.0, latency=latency, bad_msgs=float(self.stats.bad),
                 missed=float(self.stats.missed))
        v.update(self.metrics.values())
        self.last_tele = v
        flags = (0 if has_rates else wire.CTRL_ESTIMATED_RATES) | (wire.CTRL_STALE if stale else 0)
        self.tseq += 1
        self.tele_pub.put(wire.encode_telemetry(wire.TelemetryMsg(self.tseq, time.time(), v, flags, self.epoch)))

    def _monitor(self):
        """Report a stale state link (no command is sent without a fresh state) and its recovery."""
        while not self.stop.wait(0.01):
            last = self.last_state_wall
            if last is None or self.is_stale:
                continue
            age = time.perf_counter() - last
            if age > self.stale:
                self.is_stale = True
                self.stats.lost_links += 1
                self.say(f"state stale ({age * 1e3:.0f} ms): link lost, not commanding")
                try:
                    v = dict(self.last_tele, state_age=age)
                    self.tseq += 1
                    self.tele_pub.put(wire.encode_telemetry(wire.TelemetryMsg(self.tseq, time.time(), v,
                                                                              wire.CTRL_STALE, self.epoch)))
                except Exception:
                    pass

    def serve(self) -> int:
        try:
            return super().serve()
        finally:
            s = self.stats.summary()
            if self.record_path:
                import json
                np.savez(self.record_path, latency=self.stats.lat[:min(self.stats.n_lat, LAT_RING)],
                         stats=json.dumps(s))
            self.say(f"stopped: {s['periods']} commands, compute p50 {s['latency_ms_p50']:.3f} ms p99 "
                     f"{s['latency_ms_p99']:.3f} ms, lost {s['missed']}, bad {s['bad']}, dup {s['duplicate']}, "
                     f"stale {s['stale']}")

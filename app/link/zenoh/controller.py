"""The controller node: the rules of app.link.controller_side over Zenoh.

It claims the robot (app.link.zenoh.ownership), binds to the robot run announced by the
plant's liveliness token, answers each state it can use with torques, re-sends the cached
command for a re-sent state, answers a state it cannot use with zero torque and
CTRL_UNUSABLE, estimates rates when the robot sends none, serves `params` and publishes
`telemetry` with the running metrics P1-P4. Log lines are rate-limited per reason.
"""
from __future__ import annotations

import inspect
import json
import math
import threading
import time

import numpy as np
import zenoh

from snakevhc.app.link import wire
from snakevhc.app.link.controller_side import DROP, REFUSE, RESEND, ControllerLink, running_metrics, safe_torque
from snakevhc.app.link.params import ParamsService
from snakevhc.app.link.ratelog import RateLimitedLog
from snakevhc.app.link.zenoh import session as zs
from snakevhc.app.link.zenoh.ownership import claim
from snakevhc.control.controller import Controller
from snakevhc.control.rate_estimator import RateFilter, fill_rates
from snakevhc.sim.plant import Plant

DEFAULT_STALE = 0.05
LAT_RING = 1 << 17


class ControllerNode:
    """The controller on the wire (see the module docstring); OwnershipError if another one owns the robot."""

    def __init__(self, scenario, session, robot="sim", stale=DEFAULT_STALE, telemetry_every=10,
                 rate_filter: RateFilter | None = None, quiet=False, record=None, report_every=5.0, wait=False):
        self.session, self.keys, self.sc, self.N = session, wire.keys(robot), scenario, scenario.robot.N
        self.stale, self.telemetry_every = float(stale), max(1, int(telemetry_every))
        self.rate_filter, self.rate_state = rate_filter or RateFilter(n_angles=self.N), None
        self.quiet, self.record_path = quiet, record
        self.stop, self.lock, self.pending_sc, self.announces = threading.Event(), threading.Lock(), None, []
        self.log = RateLimitedLog(self.say, interval=report_every or 5.0)
        Controller(scenario).step(Plant(scenario).measure(), 0.0)  # compile the kernels before the first state
        self._hold = "hold" in inspect.signature(Controller.step).parameters
        self.epoch, self.seq, self.tseq = zs.new_epoch(), 0, 0
        self.tokens = claim(session, self.keys, self.epoch, wait, self.say, self.stop)
        self.link, self.dec, self.enc = ControllerLink(self.N, scenario.control_period), wire.StateDecoder(self.N), \
            wire.CmdEncoder(self.N - 1)
        self.zero, self.lat, self.n_lat, self.periods, self.late = np.zeros(self.N - 1), np.zeros(LAT_RING), 0, 0, 0
        self.last_state_wall, self.is_stale, self.last_tele, self.last_latency = None, False, {}, math.nan
        self._restart()
        self.params = ParamsService(self._current_sc, self._apply_sc)
        self.cmd_pub = zs.publisher(session, self.keys.cmd)
        self.tele_pub = session.declare_publisher(self.keys.telemetry, congestion_control=zenoh.CongestionControl.DROP)
        self.events_pub = session.declare_publisher(self.keys.events)
        self.state_sub = session.declare_subscriber(self.keys.state, zenoh.handlers.FifoChannel(256))
        lv = session.liveliness()
        self.subs = [session.declare_queryable(self.keys.params, self._on_query),
                     lv.declare_subscriber(self.keys.alive_plant + "/**", self._on_plant, history=True),
                     lv.declare_subscriber(self.keys.alive_controller + "/**", self._on_rival)]

    def say(self, msg):
        if not self.quiet:
            zs.log(f"controller[{self.keys.robot}]: {msg}")

    # -- Zenoh callbacks: light work only --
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
            query.reply(query.key_expr, self.params.handle(query.payload.to_bytes() if query.payload else b""))
        except Exception as exc:  # never let a query take the node down
            self.log.note("params", f"params query failed: {exc}")

    def _on_plant(self, sample):
        epoch = wire.epoch_of_alive_key(sample.key_expr, self.keys.alive_plant)
        alive = sample.kind == zenoh.SampleKind.PUT
        if epoch is not None:
            with self.lock:
                self.announces.append((epoch, alive))
        self.say(f"robot run {sample.key_expr} " + ("announced" if alive else "gone (liveliness lost)"))

    def _on_rival(self, sample):
        key = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.PUT and wire.epoch_of_alive_key(key, self.keys.alive_controller) not in (
                None, self.epoch):
            self.log.note("rival", f"another controller token appeared ({key}); this controller keeps the robot")

    # -- the loop --
    def _restart(self):
        with self.lock:
            self.sc, self.pending_sc = self.pending_sc or self.sc, None
        self.ctrl, self.metrics, self.rate_state = Controller(self.sc), running_metrics(self.sc), None

    def loop(self):
        threading.Thread(target=self._monitor, daemon=True).start()
        self.say(f"owns robot {self.keys.robot!r} as run {self.epoch:08x}: {self.sc.name} ({self.sc.controller}), "
                 f"stale after {self.stale * 1e3:.0f} ms")
        recv = self.state_sub.recv
        while not self.stop.is_set():
            sample = recv()
            self.handle(sample.payload.to_bytes(), time.perf_counter())

    def handle(self, buf, t_rx):
        """Answer one state message by the rules of ControllerLink."""
        link = self.link
        if self.announces:
            with self.lock:
                ann, self.announces = self.announces, []
            for e, alive in ann:
                link.announce(e, alive)
        usable, why = True, ""
        try:
            seq, t, flags, epoch, has_rates = self.dec.decode(buf)
        except wire.WireError as exc:
            try:
                typ, _, flags, epoch, seq, t = wire.peek_header(buf)
            except wire.WireError:
                typ = None
            if typ != wire.TYPE_STATE:
                link.bad()
                self.log.note("bad", f"dropped bad state message ({link.n_bad} so far): {exc}")
                return
            usable, why, has_rates = False, str(exc), True
        v = link.offer(seq, t, flags, epoch, usable, t_rx)
        if v.action == DROP:
            if v.reason != "duplicate":
                self.log.note(v.reason, f"dropped {v.reason} state (seq {seq}, run {epoch:08x}; bound to "
                                        f"{link.epoch or 0:08x} at seq {link.seq}): {link.counts[v.reason]} so far")
            return
        if v.action == RESEND:
            self.cmd_pub.put(link.cached)
            return
        if v.new_run:
            self._restart()
            self.say(f"bound to robot run {epoch:08x} at seq {seq}")
        if self.is_stale:
            self.log.note("recovered", f"state link recovered after {t_rx - self.last_state_wall:.3f} s; commanding again")
            self.is_stale = False
        self.last_state_wall = t_rx
        if v.action == REFUSE:
            return self._refuse(seq, v.reason, why)
        if self.pending_sc is not None:
            with self.lock:
                new_sc, self.pending_sc = self.pending_sc, None
            try:
                self.ctrl.update(new_sc)
                self.sc = new_sc
            except ValueError as exc:
                self.say(f"parameter update refused: {exc}")
        y = self.dec.y
        if not has_rates:
            self.rate_state = fill_rates(self.rate_filter, self.rate_state, t, y, self.N)
        u, tele = self.ctrl.step(y, t, hold=v.hold) if self._hold else self.ctrl.step(y, t)
        u, ok = safe_torque(u, self.sc.robot.u_max)
        if not ok:
            link.refuse_output()
            return self._refuse(seq, "nonfinite_output", "the controller's torques were not finite")
        self._send(seq, u, 0 if has_rates else wire.CTRL_ESTIMATED_RATES, t_rx)
        un, ua = float(np.sqrt(u @ u)), float(np.abs(u).max())
        self.metrics.add(t, tele["h"], un, ua, math.nan)
        if self.seq % self.telemetry_every == 0:
            self.publish_telemetry(dict(tele, u_norm=un, u_absmax=ua, theta_N=float(y[self.N - 1])), has_rates)

    def _send(self, seq, u, flags, t_rx):
        self.seq += 1
        buf = self.enc.encode(self.seq, seq, time.time(), u, flags, self.epoch)
        self.cmd_pub.put(buf)
        self.link.remember(buf)
        dt = time.perf_counter() - t_rx
        self.lat[self.n_lat % LAT_RING], self.n_lat, self.periods = dt, self.n_lat + 1, self.periods + 1
        self.late += dt > self.sc.control_period
        self.last_latency = dt

    def _refuse(self, seq, reason, why):
        self._send(seq, self.zero, wire.CTRL_UNUSABLE, time.perf_counter())
        self.log.note(reason, f"state {seq} unusable ({reason}{': ' + why if why else ''}): answered with zero "
                              f"torque ({self.link.counts['refused']} so far)")

    def publish_telemetry(self, v, has_rates, flags=0):
        v.update(px=float(self.ctrl.p[0]), py=float(self.ctrl.p[1]), state_seq=float(self.link.seq),
                 state_age=0.0, latency=self.last_latency, bad_msgs=float(self.link.n_bad),
                 missed=float(self.link.counts["lost"]), **self.metrics.values())
        self.last_tele = v
        self.tseq += 1
        flags |= 0 if has_rates else wire.CTRL_ESTIMATED_RATES
        self.tele_pub.put(wire.encode_telemetry(wire.TelemetryMsg(self.tseq, time.time(), v, flags, self.epoch)))

    def _monitor(self):
        """Report a stale state link (no command is sent without a fresh state) and its recovery."""
        while not self.stop.wait(0.01):
            last = self.last_state_wall
            if last is None or self.is_stale or time.perf_counter() - last <= self.stale:
                continue
            self.is_stale = True
            age = time.perf_counter() - last
            self.log.note("stale", f"state stale ({age * 1e3:.0f} ms): link lost, not commanding")
            try:
                self.publish_telemetry(dict(self.last_tele, state_age=age), True, wire.CTRL_STALE)
            except Exception:
                pass

    def summary(self) -> dict:
        lat = self.lat[:min(self.n_lat, LAT_RING)]
        p = (np.percentile(lat, [50, 99]) * 1e3).tolist() if len(lat) else [math.nan] * 2
        return dict(periods=self.periods, latency_ms_p50=p[0], latency_ms_p99=p[1], late=int(self.late),
                    **self.link.counts)

    def serve(self) -> int:
        try:
            return zs.serve(self.loop, self.stop, self.session, self.say)
        finally:
            s = self.summary()
            if self.record_path:
                np.savez(self.record_path, latency=self.lat[:min(self.n_lat, LAT_RING)], stats=json.dumps(s))
            self.say(f"stopped: {s['periods']} commands, compute p50 {s['latency_ms_p50']:.3f} ms p99 "
                     f"{s['latency_ms_p99']:.3f} ms; dropped/refused: {self.log.summary() or 'none'}; "
                     + ", ".join(f"{k} {n}" for k, n in self.link.counts.items() if n))

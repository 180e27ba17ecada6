"""The plant node: a simulated robot on the wire, a thin adapter over app.link.robot.RobotLink.

Publishes ``state`` each period and ``status`` at ~2 Hz, judges ``cmd`` and ``events`` with
RobotLink's rules. Lockstep: each period waits for the command answering its state (re-sent
every ``retransmit`` s), bit-identical to Simulation. Real time: a wall-clock tick applying
the held command; robot time starts with the first command of each robot epoch.
"""
from __future__ import annotations

import collections
import json
import math
import threading
import time

import numpy as np
import zenoh

from snakevhc.app.link import wire
from snakevhc.app.link.robot import LogLimiter, RobotLink, runaway
from snakevhc.app.link.zenoh.node import (  # noqa: F401 - re-exported for the controller node
    DEFAULT_STALE,
    DEFAULT_WATCHDOG,
    LAT_RING,
    LinkStats,
    PeriodRecord,
    _log,
    _new_epoch,
    _Node,
    _publisher,
    sleep_until,
)
from snakevhc.sim.noise import noise_source
from snakevhc.sim.plant import Plant


def torque_limit_error(sc, allow_inf: bool) -> str | None:
    """Why the plant may not run with this scenario's torque limit, or None."""
    if allow_inf or math.isfinite(sc.robot.u_max):
        return None
    return ("robot.u_max is infinite: a plant node needs a finite torque limit (--set robot.u_max=...); "
            "--no-torque-limit runs without one (simulation only)")


class PlantNode(_Node):
    """The simulated robot on the wire (see the module docstring)."""

    def __init__(self, scenario, session, robot="sim", lockstep=False, watchdog=DEFAULT_WATCHDOG, duration=None,
                 with_rates=True, drop_state=0.0, fault_seed=1, record=None, retransmit=0.02, quiet=False,
                 report_every=5.0, no_torque_limit=False, handover=False, paused=False):
        super().__init__(session, robot)
        if (msg := torque_limit_error(scenario, no_torque_limit)):
            raise ValueError(msg)
        self.sc, self.no_limit, self.quiet, self.record_path = scenario, no_torque_limit, quiet, record
        self.duration = None if duration is None else float(duration)
        self.with_rates, self.drop_state, self.retransmit = with_rates, float(drop_state), float(retransmit)
        self.fault_rng = np.random.default_rng(fault_seed)
        Plant(scenario).apply(np.zeros(scenario.robot.N - 1))  # compile the kernels before the clock starts
        self.link = RobotLink(scenario.robot.N - 1, scenario.robot.u_max, watchdog, lockstep, handover, paused=paused)
        self.lock, self.answer = threading.Lock(), threading.Event()
        self.events, self.stats = collections.deque(maxlen=256), LinkStats()
        self.limit = LogLimiter(report_every or 5.0)
        self._new_plant(scenario)
        self.state_pub = _publisher(session, self.keys.state)
        self.status_pub = session.declare_publisher(self.keys.status)
        self.cmd_sub = session.declare_subscriber(self.keys.cmd, zenoh.handlers.FifoChannel(1024))
        self.ev_sub = session.declare_subscriber(self.keys.events, self._on_event)
        self.token = session.liveliness().declare_token(self.keys.alive_plant)
        self.ctl_watch = session.liveliness().declare_subscriber(self.keys.alive_controller + "/**", self._on_alive,
                                                                 history=True)

    def _new_plant(self, sc):
        self.sc, self.plant, self.N = sc, Plant(sc), sc.robot.N
        self.y, self.pub_k = self.plant.measure().copy(), None
        if getattr(self, "rec", None) is None or self.rec.u.shape[1] != self.N - 1:
            self.rec = PeriodRecord(self.N - 1)  # kept across resets of the same robot

    # -- Zenoh callbacks: light work only
    def _on_alive(self, sample):
        tail = str(sample.key_expr)[len(self.keys.alive_controller):].strip("/")
        try:
            epoch = int(tail, 16) if tail else None
        except ValueError:
            return
        with self.lock:
            self.link.controller_alive(epoch, sample.kind == zenoh.SampleKind.PUT, time.perf_counter())
        if epoch is None:
            self.say("controller " + ("present" if sample.kind == zenoh.SampleKind.PUT else "gone (liveliness lost)"))

    def _on_event(self, sample):
        try:
            self.events.append(wire.decode_event(sample.payload.to_bytes()))
        except wire.WireError as exc:
            self.say(f"dropped bad event: {exc}")
        self.answer.set()  # a waiting lockstep period looks at it

    def say(self, msg, kind=None):
        line = msg if kind is None else self.limit(kind, msg, time.perf_counter())
        if line and not self.quiet:
            _log(f"plant[{self.keys.robot}] t={self.plant.t:.3f}: {line}")

    # -- the period
    def handle_events(self):
        while self.events:
            ev = self.events.popleft()
            with self.lock:
                act = self.link.event(ev)
            self.say(f"event {ev['event']}", "event-" + ev["event"])
            if act and act[0] == "reset":
                self.reset(act[1], act[2])
            elif act and act[0] == "release":
                with self.lock:
                    self.link.release(act[1])
            elif act and act[0] == "set" and isinstance(act[1], dict) and isinstance(act[1].get("noise"), dict):
                try:
                    self.sc = self.sc.with_overrides({"noise": act[1]["noise"]})
                    self.plant.scenario, self.plant.noise = self.sc, noise_source(self.sc, start_period=self.plant.k)
                    self.say(f"sensor noise set: {json.dumps(act[1]['noise'])}")
                except Exception as exc:  # noqa: BLE001 - a bad event never ends the node
                    self.say(f"refused set event: {exc}")

    def reset(self, changes, paused):
        try:
            sc = self.sc.with_overrides(changes) if changes else self.sc
            if (msg := torque_limit_error(sc, self.no_limit)):
                raise ValueError(msg)
        except Exception as exc:  # noqa: BLE001
            self.say(f"reset refused: {exc}")
            return
        self._new_plant(sc)
        with self.lock:
            self.link.reset(paused, n_joints=sc.robot.N - 1, u_max=sc.robot.u_max)
        self.say(f"reset: t = 0, new epoch {self.link.epoch:08x}, N = {sc.robot.N}, {sc.controller}"
                 + (f", set {json.dumps(changes)}" if changes else ""))

    def publish(self, again=False):
        """A state of the current period (a new seq), or the same state again with the current flags."""
        with self.lock:
            if again:
                seq, flags = self.link.seq, self.link.republish(time.perf_counter())
            else:
                seq, flags = self.link.publish(time.perf_counter())
                self.pub_k = (self.plant.k, self.link.epoch)
        self.buf = wire.encode_state_y(seq, self.plant.t, self.N, self.y, flags, self.with_rates, self.link.epoch)
        if not (self.drop_state and self.fault_rng.random() < self.drop_state):  # injected fault: state lost
            self.state_pub.put(self.buf)

    def published(self):
        """The state of this period is out already (one state per period, however long it waits)."""
        return self.link.seq >= self.link.seq0 and self.pub_k == (self.plant.k, self.link.epoch)

    def step(self, now):
        with self.lock:
            u = self.link.torque(now)
            self.link.advanced(1)
            if not self.link.lockstep and (self.link.latest is None or self.link.latest[1] != self.link.seq):
                self.stats.missed += 1  # no answer to the last state by this tick (held one or none applied)
        ua = self.plant.apply(u)
        self.stats.periods += 1
        if self.record_path:
            self.rec.add(time.time(), self.plant.t, self.link.seq, self.link.flags(), ua,
                         self.link.owner or 0 if np.any(ua) else 0, 0.0)
        y = self.plant.measure()
        if runaway(self.plant.x) or runaway(y):
            with self.lock:
                self.link.diverge(f"the plant state left the finite range at t = {self.plant.t:.3f} s")
        else:
            self.y = y.copy()

    def done(self):
        return self.plant.t >= (self.sc.duration if self.duration is None else self.duration) - 1e-12

    def loop(self):
        mode = "lockstep" if self.link.lockstep else f"real time at {1 / self.sc.control_period:.0f} Hz"
        self.say(f"running {self.sc.name}, {mode}, watchdog {self.link.watchdog * 1e3:.0f} ms, torque limit "
                 f"{self.sc.robot.u_max:g} N m; robot time starts with the first command")
        threading.Thread(target=self._rx_loop, daemon=True).start()
        threading.Thread(target=self._housekeeping, daemon=True).start()
        tick, T = time.perf_counter(), self.sc.control_period
        while not self.stop.is_set() and not self.done():
            self.handle_events()
            if self.link.budget(1) == 0 or not (self.link.started or self.link.lockstep):
                self.publish(again=self.published())  # paused, diverged or waiting for the first command
                self.stop.wait(self.retransmit)
                tick = time.perf_counter()
            elif self.link.lockstep:
                if not self.published():
                    self.publish()
                self.answer.clear()
                while not self.link.answered() and not self.events and not self.stop.is_set():
                    if not self.answer.wait(self.retransmit) and not self.link.answered():
                        self.publish(again=True)
                        with self.lock:
                            self.link.check_watchdog(time.perf_counter())
                if self.link.answered() and not self.events:
                    self.step(time.perf_counter())
            else:
                tick += T
                sleep_until(tick)
                now = time.perf_counter()
                if now - tick > T:  # overran a whole period: re-anchor the clock, count the misses
                    self.stats.missed += int((now - tick) / T)
                    tick = now
                self.step(now)
                self.publish()
        if self.done() and not self.published():
            self.publish()  # the state at the end of the run
        self.stop.set()

    def _rx_loop(self):
        try:
            while not self.stop.is_set():
                s = self.cmd_sub.recv()
                now = time.perf_counter()
                with self.lock:
                    why = self.link.on_cmd(s.payload.to_bytes(), now)
                    if why is None:
                        self.stats.add_latency(now - self.link.pub[self.link.latest[1] % len(self.link.pub)])
                if self.link.answered():
                    self.answer.set()
        except zenoh.ZError:
            pass

    def _housekeeping(self):
        """Status at ~2 Hz and the state machine's notes, rate-limited, on the log."""
        while not self.stop.wait(1.0 / wire.STATUS_HZ):
            with self.lock:
                notes, self.link.notes = list(self.link.notes), collections.deque(maxlen=64)
                st = self.link.status(self.plant.t, time.perf_counter())
            for kind, msg in notes:
                self.say(msg, kind)
            try:
                self.status_pub.put(wire.encode_status(self.keys.robot, st))
            except zenoh.ZError:
                return

    def serve(self) -> int:
        try:
            return super().serve()
        finally:
            st = dict(self.stats.summary(), drops=self.link.drops, watchdog_trips=self.link.wd_trips, **{
                k: self.link.drops[k] for k in ("bad", "stale", "duplicate", "foreign")})
            if self.record_path:
                lat = self.stats.lat[:min(self.stats.n_lat, LAT_RING)]
                self.rec.save(self.record_path, x=self.plant.x, latency=lat, stats=json.dumps(st))
            self.say(f"stopped: {st['periods']} periods, latency p50 {st['latency_ms_p50']:.3f} ms p99 "
                     f"{st['latency_ms_p99']:.3f} ms, missed {st['missed']}, drops {json.dumps(self.link.drops)}, "
                     f"watchdog trips {self.link.wd_trips}")


__all__ = ["PlantNode", "LinkStats", "sleep_until", "torque_limit_error"]

"""The local live loop: Simulation at a time scale, seen and steered only through Zenoh.

A thin adapter over ``Simulation`` and ``app.link.robot.RunControl`` (the same pause, step n,
e-stop, reset [set] and divergence rules as the plant node). Publishes ``state`` (noise-free
measurement) and ``telemetry`` (latest row, live P1-P4) at up to ``publish_hz``, ``history``
(rows every ``history_every`` periods in robot time) and ``status`` (~2 Hz); serves ``params``;
declares both liveliness tokens, so any observer treats it like a remote robot.
Run it as its own process: ``python -m snakevhc.app.link.zenoh.local --listen ENDPOINT``.
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import signal
import sys
import threading
import time

import numpy as np

from snakevhc.app.link import wire
from snakevhc.app.link.params import SETTABLE, ParamsService
from snakevhc.app.link.robot import DROP_REASONS, RunControl
from snakevhc.app.link.zenoh.session import add_session_args, session_from_args
from snakevhc.app.record.shadow import shadow_key, shadow_reply
from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import Simulation, add_records
from snakevhc.app.runtime.status import STATUS_OK, STATUS_TEXT
from snakevhc.app.scenario import ScenarioError, load_scenario
from snakevhc.control.metrics import StreamingMetrics
from snakevhc.sim.sensors import measure_np

MAX_SCALE, FAST, CHUNK_WALL_S = 1000.0, 0.0, 0.004  # scale 0: as fast as possible; chunk wall time
LINK = {"state_age": 0.0, "latency": 0.0, "bad_msgs": 0.0, "missed": 0.0}  # no wire inside the local loop
COLS = np.array([REC.get(k, -1) for k in wire.TELEMETRY_FIELDS])  # record column of each telemetry field


def scale_value(v) -> float:
    """A valid time scale: 0 (as fast as possible) or in [0.01, MAX_SCALE]."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"scale must be a finite number, got {v!r}")
    if float(v) != FAST and not 0.01 <= v <= MAX_SCALE:
        raise ValueError(f"scale must be 0 (as fast as possible) or in [0.01, {MAX_SCALE:g}], got {v!r}")
    return float(v)


def telemetry_rows(rec, metrics: dict, seq: float):
    """(m, 1 + TELEMETRY_SIZE) rows (t, TELEMETRY_FIELDS...) of engine records."""
    out = np.full((len(rec), 1 + len(COLS)), np.nan)
    out[:, 0] = rec[:, REC["t"]]
    have = COLS >= 0
    out[:, 1:][:, have] = rec[:, COLS[have]]
    for k, v in {**LINK, **metrics, "state_seq": seq}.items():
        if k in wire.TELEMETRY_FIELDS:
            out[:, 1 + wire.TELEMETRY_FIELDS.index(k)] = v
    return out


class LiveLoop:
    """Simulation in real time x scale, publishing and obeying over a Zenoh session."""

    def __init__(self, session, robot: str, scenario, scale: float = 1.0, publish_hz: float = 60.0,
                 paused: bool = False, history_every: int = 10):
        self.keys, self.base, self.sim = wire.keys(robot), scenario, Simulation(scenario)
        self.scale, self.every = scale_value(scale), max(1, int(history_every))
        self.publish_dt = 1.0 / max(1.0, min(float(publish_hz), 1000.0))
        self.rc, self.seq, self.hseq = RunControl(paused), 0, 0
        self._lock, self._pending, self._stop = threading.Lock(), None, threading.Event()
        self._events = collections.deque(maxlen=256)
        self._shadows = collections.deque(maxlen=4)  # shadow-run queries waiting for the loop's next chunk
        self.periods_run, self.compute_s = 0, 0.0
        self._new_run()
        self.params = ParamsService(self._get_scenario, self._apply_scenario, settable=SETTABLE + ("robot",))
        put = session.declare_publisher
        self.pubs = {k: put(getattr(self.keys, k)) for k in ("state", "telemetry", "history", "status")}
        self.handles = [session.declare_queryable(self.keys.params, self._on_query),
                        session.declare_subscriber(self.keys.events, self._on_event),
                        session.declare_queryable(shadow_key(robot), self._on_shadow_query),
                        session.liveliness().declare_token(self.keys.alive_plant),
                        session.liveliness().declare_token(self.keys.alive_controller), *self.pubs.values()]

    def _new_run(self):
        sc = self.sim.scenario
        self.metrics = StreamingMetrics(sc.window)
        self.hist, self.last, self._y = [], None, measure_np(sc.robot.N, sc.robot.l, self.sim.x)

    # ---- Zenoh callbacks: copy and return
    def _on_query(self, query):
        try:
            query.reply(self.keys.params, self.params.handle(query.payload.to_bytes() if query.payload else b""))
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
        if sc.robot.N != self.base.robot.N or sc.control_period != self.base.control_period:
            raise ValueError("robot.N and control_period apply on reset only (send a reset event with set)")
        with self._lock:
            self._pending = sc

    # ---- the loop
    def handle_event(self, ev):
        if ev["event"] == "resume" and "scale" in ev:
            try:
                self.scale = scale_value(ev["scale"])
            except ValueError as exc:
                print(f"snakevhc live: {exc}", file=sys.stderr)
        act = self.rc.event(ev)
        if act and act[0] == "reset":
            with self._lock:  # parameters accepted just before the reset apply to the new run
                sc, self._pending = self._pending or self.base, None
            try:
                sc = sc.with_overrides(act[1]) if act[1] else sc
            except ScenarioError as exc:
                print(f"snakevhc live: reset refused: {exc}", file=sys.stderr)
                return
            self.base = sc
            self.sim.reset(sc)
            self.rc.reset(act[2])
            self._new_run()
        self._anchor()

    def _anchor(self):
        self.t_wall0, self.k0 = time.perf_counter(), self.sim.k

    def advance(self, n):
        """Run up to n periods under the run's rules; returns how many ran."""
        n = self.rc.budget(n)
        if n <= 0:
            return 0
        t0, k0, sim = time.perf_counter(), self.sim.k, self.sim
        rec = sim.advance(n, estop=self.rc.estop)
        self.compute_s += time.perf_counter() - t0
        self.periods_run += len(rec)
        self.rc.advanced(len(rec))
        if len(rec):
            self.last = rec[-1].copy()
            self.rc.saturated = bool(self.last[REC["saturated"]] > 0)
            add_records(self.metrics, rec, sim.scenario.path)
            first = (-k0) % self.every
            if first < len(rec):
                self.hist.append(rec[first::self.every].copy())
        if sim.status != STATUS_OK:
            self.rc.diverge(f"{STATUS_TEXT[sim.status]} at t = {sim.t:.3f} s")
            print(f"snakevhc live: diverged: {self.rc.diverged}", file=sys.stderr)
        return len(rec)

    def publish(self, status=False):
        """One state and telemetry message of the loop now, the history rows since the last call."""
        sim = self.sim
        flags = self.rc.flags() | wire.HAS_RATES
        if np.all(np.isfinite(sim.x)):
            self._y = measure_np(sim.N, sim.scenario.robot.l, sim.x)
        self.seq += 1
        self.pubs["state"].put(wire.encode_state_y(self.seq, sim.t, sim.N, self._y, flags, True, self.rc.epoch))
        m = {k: v for k, v in self.metrics.values().items() if k in ("P1", "P2", "P3", "P4")}
        if self.hist:
            rows = telemetry_rows(np.concatenate(self.hist), m, self.seq)
            self.hist = []
            for i in range(0, len(rows), wire.MAX_HISTORY_ROWS):
                self.hseq += 1
                self.pubs["history"].put(wire.encode_history(self.hseq, rows[i:i + wire.MAX_HISTORY_ROWS],
                                                             self.rc.epoch, flags))
        if self.last is not None:
            row = telemetry_rows(self.last[None, :], m, self.seq)[0]
            t, *values = row
            msg = wire.TelemetryMsg(self.seq, t, dict(zip(wire.TELEMETRY_FIELDS, values)), 0, self.rc.epoch)
            self.pubs["telemetry"].put(wire.encode_telemetry(msg))
        if status:
            rc = self.rc
            self.pubs["status"].put(wire.encode_status(self.keys.robot, dict(
                t=sim.t, epoch=rc.epoch, seq=self.seq, flags=wire.flag_names(flags), flag_bits=flags, owner=None,
                owner_alive=None, drops=dict.fromkeys(DROP_REASONS, 0), last_drop={"reason": "", "detail": ""},
                watchdog={"tripped": False, "timeout_s": None, "trips": 0}, started=True,
                periods=rc.periods, steps_left=rc.steps_left, diverged=rc.diverged, mode="local", scale=self.scale,
                saturation={"saturated": rc.saturated, "u_max": sim.scenario.robot.u_max, "periods": None})))

    def run(self):
        """Loop until stop(): periods to track wall time x scale, events between chunks."""
        self._anchor()
        next_pub = next_status = 0.0
        while not self._stop.is_set():
            while self._events:
                self.handle_event(self._events.popleft())
            self._start_shadows()
            with self._lock:
                pending, self._pending = self._pending, None
            if pending is not None:
                self.base = pending
                self.sim.update(pending)
            T, cap = self.sim.scenario.control_period, max(1, int(CHUNK_WALL_S / max(self._cost(), 1e-7)))
            n = cap if self.scale == FAST else self.k0 + int((time.perf_counter() - self.t_wall0) * self.scale / T) \
                - self.sim.k
            if n > 20 * cap:  # fell far behind (slow machine): do not try to catch up
                self._anchor()
            ran = self.advance(min(n, cap)) if n > 0 else 0
            if self.rc.budget(1) == 0:
                self._anchor()  # paused or stopped: robot time does not owe wall time
            now = time.perf_counter()
            if now >= next_pub:
                self.publish(status=now >= next_status)
                next_pub, next_status = now + self.publish_dt, next_status if now < next_status else now + 0.5
            if not ran:
                time.sleep(0.01 if self.rc.budget(1) == 0 else 0.0002)
            elif self.scale != FAST:
                wait = self.t_wall0 + (self.sim.k - self.k0 + 1) * T / self.scale - time.perf_counter()
                time.sleep(min(max(wait, 0.0), 0.01, max(next_pub - time.perf_counter(), 0.0)) or 0.0002)
            else:
                time.sleep(0)  # let the Zenoh threads in

    # ---- shadow runs: a fork of the live Simulation run ahead with proposed values, off the loop thread
    def _on_shadow_query(self, query):
        """Zenoh thread: queue the query; the loop forks at its next chunk boundary (never mid-advance)."""
        self._shadows.append(query)

    def _start_shadows(self):
        while self._shadows:
            query = self._shadows.popleft()
            fork = self.sim.fork()
            threading.Thread(target=self._shadow_reply, args=(query, fork, self.sim.k, self.rc.epoch),
                             name="shadow-run", daemon=True).start()

    def _shadow_reply(self, query, fork, k0, epoch):
        try:
            body = json.loads(bytes(query.payload.to_bytes()).decode()) if query.payload else {}
            reply = shadow_reply(fork, body, k0, self.every, epoch)
        except Exception as exc:  # noqa: BLE001 - a bad query never stops the loop
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        try:
            query.reply(query.key_expr, json.dumps(reply, allow_nan=False).encode())
        except Exception as exc:  # noqa: BLE001
            print(f"snakevhc live: shadow reply failed: {exc}", file=sys.stderr)

    def _cost(self):
        return self.compute_s / self.periods_run if self.periods_run > 100 else 2e-5

    def stop(self):
        self._stop.set()

    def close(self):
        for h in self.handles:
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
    ap.add_argument("--history-every", type=int, default=10, metavar="K", help="history row every K periods")
    ap.add_argument("--paused", action="store_true")
    add_session_args(ap, role="plant")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
        scale_value(args.scale)
        if args.history_every < 1:
            raise ValueError(f"--history-every must be >= 1, got {args.history_every}")
    except (ScenarioError, ValueError) as exc:
        print(f"snakevhc live: error: {exc}", file=sys.stderr)
        return 2
    session = session_from_args(args)
    loop = LiveLoop(session, args.robot, sc, args.scale, args.publish_hz, args.paused, args.history_every)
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

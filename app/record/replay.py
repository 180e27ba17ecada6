"""Replay a recording on the Zenoh bus as if it were the robot, so the dashboard attaches unchanged.

``ReplayNode`` publishes the recorded ``state`` and ``telemetry`` of a recording under
snakevhc/<robot>/ with the wire protocol (schema 1), paced by the recording's time at
``speed`` times real time, declares the plant's liveliness token, answers ``params`` get
with the recorded scenario (set is refused: a recording cannot change), and obeys the
``pause`` / ``resume`` events. A reset in the recording starts a new epoch, as a real robot
does. States are sent at most at ``publish_hz`` (the latest one), telemetry every
``telemetry_every`` periods (simulated recordings) or as recorded (bus recordings).
Reading the MCAP file in Python limits full-rate replays to roughly 10x real time.
"""
from __future__ import annotations

import json
import random
import threading
import time

import tomllib
from mcap.reader import make_reader

from snakevhc.app.link import wire
from snakevhc.app.record import schema
from snakevhc.app.record.reader import iter_messages, open_recording


def state_y(m: dict):
    """(y, has_rates) of a recorded state message (the measurement layout of Plant.measure())."""
    y = list(m["phi"]) + [m["theta_N"], m["x_N"], m["y_N"]]
    if m.get("phi_dot") is None:
        return y, False
    return y + list(m["phi_dot"]) + [m["theta_N_dot"], m["x_N_dot"], m["y_N_dot"]], True


class ReplayNode:
    """See the module docstring."""

    def __init__(self, session, path, robot: str | None = None, speed: float = 1.0, publish_hz: float = 60.0,
                 telemetry_every: int = 10, quiet: bool = False):
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.rec = open_recording(path)
        self.path = str(path)
        self.robot = robot or self.rec.robot
        self.keys = wire.keys(self.robot)
        self.speed = float(speed)
        self.min_dt = 1.0 / publish_hz if publish_hz > 0 else 0.0
        self.telemetry_every = max(1, int(telemetry_every))
        self.quiet = quiet
        self.session = session
        first = next(iter_messages(self.path, "scenario", self.rec.robot), None) if "scenario" in self.rec.channels \
            else None
        self.raw = tomllib.loads(first["toml"]) if first else {}
        self.paused = threading.Event()
        self.stop = threading.Event()
        self.sent = {"state": 0, "telemetry": 0}
        self.epoch = random.SystemRandom().randrange(1, 2**32)
        self.pub_state = session.declare_publisher(self.keys.state)
        self.pub_tele = session.declare_publisher(self.keys.telemetry)
        self.sub_ev = session.declare_subscriber(self.keys.events, self._on_event)
        self.queryable = session.declare_queryable(self.keys.params, self._on_query)
        self.token = session.liveliness().declare_token(self.keys.alive_plant)

    def say(self, msg):
        if not self.quiet:
            import sys
            print(f"replay[{self.robot}]: {msg}", file=sys.stderr, flush=True)

    def _on_event(self, sample):
        try:
            ev = wire.decode_event(sample.payload.to_bytes())
        except wire.WireError:
            return
        if ev["event"] == "pause":
            self.paused.set()
        elif ev["event"] == "resume":
            self.paused.clear()

    def _on_query(self, query):
        try:
            body = query.payload.to_bytes() if query.payload is not None else b""
            req = json.loads(body or b"{}")
            if isinstance(req, dict) and "set" in req:
                reply = {"v": 1, "ok": False, "error": "a replayed recording cannot change its parameters"}
            else:
                reply = {"v": 1, "ok": True, "scenario": self.raw}
            query.reply(query.key_expr, json.dumps(reply).encode())
        except Exception:  # noqa: BLE001 - a bad query never stops the replay
            pass

    def run(self) -> dict:
        """Replay to the end (or until ``stop``); the counts of messages sent."""
        prefix = schema.topic(self.rec.robot, "")
        topics = [prefix + n for n in ("state", "telemetry", "events", "scenario")]
        sim = self.rec.kind == schema.KIND_SIMULATION
        ns0 = None
        wall0 = time.perf_counter()
        paused_at = None
        last_state_wall = -1e9
        pending_state = None
        estop = False
        with open(self.path, "rb") as f:
            for _sch, ch, msg in make_reader(f).iter_messages(topics=topics, log_time_order=True):
                if self.stop.is_set():
                    break
                name = ch.topic[len(prefix):]
                m = json.loads(msg.data)
                if ns0 is None:
                    ns0 = msg.log_time
                while self.paused.is_set() and not self.stop.is_set():  # the recording's clock stops
                    paused_at = paused_at or time.perf_counter()
                    time.sleep(0.02)
                if paused_at is not None:
                    wall0 += time.perf_counter() - paused_at
                    paused_at = None
                target = wall0 + (msg.log_time - ns0) * 1e-9 / self.speed
                now = time.perf_counter()
                if target > now:
                    if pending_state is not None:
                        self._send_state(*pending_state)
                        pending_state, last_state_wall = None, now
                    time.sleep(target - now)
                if name == "scenario":
                    self.raw = tomllib.loads(m["toml"])
                    if m.get("seq", 0) > 0:
                        self.epoch = random.SystemRandom().randrange(1, 2**32)  # a reset: a new run
                elif name == "events":
                    if m["event"] == "estop":
                        estop = True
                    elif m["event"] == "reset":
                        estop = False
                elif name == "state":
                    seq = m["n"] + 1 if sim else m["seq"]
                    flags = (wire.ESTOP if estop else 0) if sim else m.get("flags", 0)
                    pending_state = (seq, m["t"], m, flags)
                    if time.perf_counter() - last_state_wall >= self.min_dt:
                        self._send_state(*pending_state)
                        pending_state, last_state_wall = None, time.perf_counter()
                elif name == "telemetry":
                    if sim and m["n"] % self.telemetry_every:
                        continue
                    vals = {k: (float("nan") if m.get(k) is None else m[k]) for k in wire.TELEMETRY_FIELDS
                            if k in m}
                    seq = m["n"] + 1 if sim else m["seq"]
                    self.pub_tele.put(wire.encode_telemetry(wire.TelemetryMsg(seq, m["t"], vals, 0, self.epoch)))
                    self.sent["telemetry"] += 1
        if pending_state is not None:
            self._send_state(*pending_state)
        return dict(self.sent)

    def _send_state(self, seq, t, m, flags):
        y, has = state_y(m)
        N = len(m["phi"]) + 1
        try:
            buf = wire.encode_state_y(seq, t, N, y, flags, with_rates=has, epoch=self.epoch)
        except wire.WireError:
            return
        self.pub_state.put(buf)
        self.sent["state"] += 1

    def close(self):
        self.stop.set()
        for h in (self.pub_state, self.pub_tele, self.sub_ev, self.queryable, self.token):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001
                pass


__all__ = ["ReplayNode", "state_y"]

"""The dashboard's only link to a loop: Zenoh state, telemetry, params, events, liveliness."""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from snakevhc.app.link import wire
from snakevhc.app.link.params import request
from snakevhc.app.scenario import ScenarioError, from_dict
from snakevhc.sim.sensors import reconstruct_np

HIST_MAX = 400_000  # telemetry rows kept (at 60 Hz: about 1.8 h)
HIST_FIELDS = ("t",) + wire.TELEMETRY_FIELDS


class Observer:
    """Subscribes to one robot's keys; keeps the latest state and the telemetry history."""

    def __init__(self, session, robot: str = "sim"):
        self.session = session
        self.keys = wire.keys(robot)
        self.lock = threading.Lock()
        self.state = None          # latest StateMsg
        self.state_wall = 0.0      # perf_counter() when it arrived
        self.n_state = 0           # state messages received (for rates)
        self.n_tele = 0
        self.bad = 0
        self.tele = None           # latest TelemetryMsg
        self.epoch = None
        self._rows = np.full((4096, len(HIST_FIELDS)), np.nan)
        self._n = 0
        self.alive = {"plant": False, "controller": False}
        self.scenario = None       # last scenario read from params
        self.subs = [
            session.declare_subscriber(self.keys.state, self._on_state),
            session.declare_subscriber(self.keys.telemetry, self._on_tele),
            session.liveliness().declare_subscriber(f"snakevhc/{robot}/alive/**", self._on_alive, history=True),
        ]
        self.pub_events = session.declare_publisher(self.keys.events)

    # ---- callbacks (Zenoh threads): decode, store, return
    def _on_state(self, sample):
        try:
            msg = wire.decode_state(sample.payload.to_bytes())
        except wire.WireError:
            self.bad += 1
            return
        with self.lock:
            self.state = msg
            self.state_wall = time.perf_counter()
            self.n_state += 1

    def _on_tele(self, sample):
        try:
            msg = wire.decode_telemetry(sample.payload.to_bytes())
        except wire.WireError:
            self.bad += 1
            return
        with self.lock:
            if msg.epoch != self.epoch or (self._n and msg.t < self._rows[self._n - 1, 0] - 1e-9):
                self.epoch = msg.epoch
                self._n = 0  # a new run
            if self._n == len(self._rows):
                if self._n >= HIST_MAX:
                    self._rows[: self._n // 2] = self._rows[self._n // 2: self._n]
                    self._n //= 2
                else:
                    self._rows = np.concatenate([self._rows, np.full_like(self._rows, np.nan)])
            row = self._rows[self._n]
            row[0] = msg.t
            row[1:] = [msg.values[k] for k in wire.TELEMETRY_FIELDS]
            self._n += 1
            self.tele = msg
            self.n_tele += 1

    def _on_alive(self, sample):
        key = str(sample.key_expr)
        who = key.rsplit("/", 1)[-1]
        if who in self.alive:
            self.alive[who] = sample.kind == _PUT

    # ---- reads
    def history(self) -> np.ndarray:
        """A copy of the telemetry rows of the current run (columns HIST_FIELDS)."""
        with self.lock:
            return self._rows[: self._n].copy()

    def latest(self):
        with self.lock:
            return self.state, self.state_wall, self.tele

    def pose(self, l: float):
        """(theta, p, t, flags) reconstructed from the latest state (Remark 9.3), or None."""
        st = self.state
        if st is None:
            return None
        y, _ = wire.measurement_from_state(st)
        th, _, p, _ = reconstruct_np(st.n_joints + 1, l, y)
        return th, p, st.t, st.flags

    # ---- requests
    def get_params(self, timeout=2.0) -> dict:
        r = request(self.session, self.keys.params, {}, timeout)
        if r.get("ok"):
            self._cache(r)
        return r

    def set_params(self, changes: dict, dry_run=False, timeout=3.0) -> dict:
        r = request(self.session, self.keys.params, {"set": changes, "dry_run": dry_run}, timeout)
        if r.get("ok") and not dry_run:
            self._cache(r)
        return r

    def _cache(self, reply):
        try:
            self.scenario = from_dict(reply["scenario"])
        except (ScenarioError, KeyError, TypeError):
            pass

    def event(self, name: str, **fields):
        self.pub_events.put(wire.encode_event(name, **fields))

    def close(self):
        for s in self.subs + [self.pub_events]:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001
                pass


def _sample_kind_put():
    import zenoh
    return zenoh.SampleKind.PUT


_PUT = _sample_kind_put()


def finite_or(v, default=math.nan):
    return v if isinstance(v, float) and math.isfinite(v) else default

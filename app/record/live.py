"""Record a live loop from where it is: every period, event and accepted change, to an MCAP file.

The dashboard's local loop runs the compiled period itself, so it records its own periods at
full rate (its capture: measurement, applied torques, records) while it runs on. The file
starts with the scenario and the loop's ``Simulation.snapshot`` (``start`` channel), so
``snakevhc resim`` replays it bit for bit from that state. A ``Session`` attached to the
loop's Simulation keeps the books (period index n, message seq, recording time): the loop
applies events and changes itself and reports them with ``note_*``. Encoding and writing run
in a ``BackgroundRecorder`` writer thread (the compiled loop runs without the GIL beside it);
periods are handed over in batches, by reference (the loop's capture arrays are fresh per chunk).

``record_key(robot)`` is the queryable the loop serves: JSON {"record": "start" | "stop" |
"status"} -> {"ok": true, "recording": {...}} or {"ok": false, "error": "..."}.
"""
from __future__ import annotations

import datetime
import os
import tempfile
import time

import numpy as np

from snakevhc.app.record.session import Session
from snakevhc.app.runtime.fields import RECORD_FIELDS

FLUSH_ROWS = 2000      # periods handed to the writer at once (at most)
FLUSH_S = 0.25         # ... or this often [s wall time]
PENDING = 16           # batches the writer may lag behind before the loop waits
ACTIONS = ("start", "stop", "status")


def record_key(robot: str) -> str:
    """The queryable a loop that records itself serves start/stop/status on."""
    return f"snakevhc/{robot}/record"


def default_dir() -> str:
    """Where recordings go unless told: <temp dir>/snakevhc-recordings."""
    return os.path.join(tempfile.gettempdir(), "snakevhc-recordings")


def new_path(folder: str, robot: str, now: float | None = None) -> str:
    """A new file snakevhc-<robot>-<UTC time>[-i].mcap in folder, created empty (never an existing file)."""
    os.makedirs(folder, exist_ok=True)
    stamp = datetime.datetime.fromtimestamp(time.time() if now is None else now, datetime.timezone.utc)
    base = os.path.join(folder, f"snakevhc-{robot}-{stamp:%Y%m%d-%H%M%S}")
    for i in range(1, 1000):
        path = base + (f"-{i}" if i > 1 else "") + ".mcap"
        try:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
            return path
        except FileExistsError:
            continue
    raise OSError(f"no free recording name at {base}-*.mcap")


class LiveRecording:
    """One recording of a running Simulation ``sim`` of robot ``robot`` (see the module docstring)."""

    def __init__(self, sim, robot: str, path: str, background: bool = True, compression: str = "auto"):
        from snakevhc.app.record.writer import BackgroundRecorder, McapRecorder
        cls, more = (BackgroundRecorder, {"pending": PENDING}) if background else (McapRecorder, {})
        self.path, self.robot = path, robot
        self.wall0 = time.time()
        self.writer = cls(path, robot=robot, record_fields=RECORD_FIELDS, compression=compression, **more,
                          extra_meta={"control_period": repr(sim.scenario.control_period),
                                      "scenario": sim.scenario.name, "source": "live loop",
                                      "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat()})
        self.ses = Session(sim.scenario, recorder=self.writer, sim=sim)
        self.t0 = sim.t
        self.t1 = sim.t
        self.messages = 2             # the scenario and start messages
        self._buf = []                # (k0, rec, ys, us) of consecutive periods not yet handed over
        self._rows = 0
        self._estop = False
        self._flushed = time.perf_counter()
        self.error = None

    # ---- what the loop reports
    def periods(self, k0: int, rec, ys, us, estop: bool) -> None:
        """Periods k0 ... ran (the loop's capture of them)."""
        if not len(rec):
            return
        if self._buf and (bool(estop) != self._estop):
            self.flush()
        self._estop = bool(estop)
        self._buf.append((k0, rec, ys, us))
        self._rows += len(rec)
        self.t1 = float(rec[-1, RECORD_FIELDS.index("t")])
        if self._rows >= FLUSH_ROWS or time.perf_counter() - self._flushed >= FLUSH_S:
            self.flush()

    def params(self, changes: dict) -> None:
        """An accepted parameter change takes effect at the next period."""
        self.flush()
        self.ses.note_params(changes)
        self.messages += 1

    def event(self, name: str, fields: dict, head: dict | None = None) -> None:
        """An event took effect (``head``: ``where()`` just before it, for a reset)."""
        self.flush()
        self.ses.note_event(name, fields, head)
        self.messages += 2 if name == "reset" else 1
        if name == "reset":
            self.t1 = self.ses.sim.t

    def where(self) -> dict:
        self.flush()
        return self.ses.where()

    def flush(self) -> None:
        """Hand the buffered periods to the writer (one batch: they are consecutive, one e-stop state)."""
        self._flushed = time.perf_counter()
        if not self._buf:
            return
        k0 = self._buf[0][0]
        parts = self._buf
        self._buf, self._rows = [], 0
        rec, ys, us = (np.concatenate([p[i] for p in parts]) if len(parts) > 1 else parts[0][i] for i in (1, 2, 3))
        self.ses.note_periods(k0, rec, ys, us, self._estop)
        self.messages += 3 * len(rec)

    def status(self) -> dict:
        """What is being recorded: file, robot time span, periods and messages so far."""
        n = self.ses.n + self._rows
        return {"file": self.path, "name": os.path.basename(self.path), "robot": self.robot, "periods": n,
                "messages": self.messages + 3 * self._rows, "t_start": self.t0, "t_now": self.t1,
                "wall_s": time.time() - self.wall0, "resets": self.ses.resets}

    def close(self) -> dict:
        """Finish the file; the final status, with the bytes written."""
        try:
            self.flush()
        finally:
            self.ses.close()
        st = self.status()
        st["bytes"] = os.path.getsize(self.path)
        return st


__all__ = ["LiveRecording", "record_key", "new_path", "default_dir", "ACTIONS"]

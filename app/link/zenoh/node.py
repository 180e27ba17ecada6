"""What the Zenoh nodes share: publishers, the period clock, link statistics, a per-period record, shutdown."""
from __future__ import annotations

import gc
import math
import random
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from snakevhc.app.link import wire

DEFAULT_WATCHDOG = 0.05
DEFAULT_STALE = 0.05
LAT_RING = 1 << 17


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _publisher(session, key):
    return session.declare_publisher(key, express=True, priority=zenoh.Priority.REAL_TIME,
                                     congestion_control=zenoh.CongestionControl.DROP)


def _new_epoch() -> int:
    return random.SystemRandom().randrange(1, 2**32)


def sleep_until(target: float) -> None:
    """Sleep (then yield-spin the last 0.3 ms) until perf_counter() >= target."""
    while True:
        rem = target - time.perf_counter()
        if rem <= 0:
            return
        if rem > 6e-4:
            time.sleep(rem - 4e-4)
        else:
            time.sleep(0)


@dataclass
class LinkStats:
    """Counters and latency samples of one end of the link."""

    bad: int = 0           # undecodable / wrong size / version / non-finite
    duplicate: int = 0
    stale: int = 0
    foreign: int = 0       # commands of a second controller run while the first is alive
    missed: int = 0        # deadlines missed
    periods: int = 0
    watchdog_trips: int = 0
    lost_links: int = 0
    lat: np.ndarray = field(default_factory=lambda: np.zeros(LAT_RING))
    n_lat: int = 0
    last_error: str = ""

    def add_latency(self, s: float) -> None:
        self.lat[self.n_lat % LAT_RING] = s
        self.n_lat += 1

    def summary(self) -> dict:
        lat = self.lat[:min(self.n_lat, LAT_RING)]
        pct = (np.percentile(lat, [50, 99, 99.9]) * 1e3).tolist() if len(lat) else [math.nan] * 3
        return dict(periods=self.periods, bad=self.bad, duplicate=self.duplicate, stale=self.stale,
                    foreign=self.foreign,
                    missed=self.missed, miss_share=self.missed / self.periods if self.periods else 0.0,
                    watchdog_trips=self.watchdog_trips, lost_links=self.lost_links, latency_samples=len(lat),
                    latency_ms_p50=pct[0], latency_ms_p99=pct[1], latency_ms_p999=pct[2],
                    latency_ms_max=float(lat.max() * 1e3) if len(lat) else math.nan)


class PeriodRecord:
    """Per-period log of the plant in preallocated arrays (no per-period Python objects)."""

    def __init__(self, nu, cap=65536):
        self.n = 0
        self.scal = np.zeros((cap, 6))   # wall, t, seq, flags, epoch, late
        self.u = np.zeros((cap, nu))

    def add(self, wall, t, seq, flags, u, epoch, late):
        if self.n == len(self.scal):
            self.scal = np.concatenate([self.scal, np.zeros_like(self.scal)])
            self.u = np.concatenate([self.u, np.zeros_like(self.u)])
        self.scal[self.n] = (wall, t, seq, flags, epoch, late)
        self.u[self.n] = u
        self.n += 1

    def save(self, path, **extra):
        s, u = self.scal[:self.n], self.u[:self.n]
        np.savez(path, wall=s[:, 0], t=s[:, 1], seq=s[:, 2].astype(np.int64), flags=s[:, 3].astype(np.int64),
                 cmd_epoch=s[:, 4].astype(np.int64), late=s[:, 5], u=u, u_norm=np.sqrt(np.sum(u * u, axis=1)),
                 **extra)


class _Node:
    """Signal handling and shutdown shared by both nodes."""

    def __init__(self, session, robot):
        self.session = session
        self.keys = wire.keys(robot)
        self.stop = threading.Event()
        self.exit_code = 0

    def serve(self) -> int:
        """Run self.loop in a worker thread; the main thread waits for a signal or the end."""
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        if threading.current_thread() is threading.main_thread():
            for s in old:
                signal.signal(s, lambda *_: self.stop.set())
        worker = threading.Thread(target=self._run_loop, daemon=True)
        worker.start()
        try:
            while not self.stop.wait(0.1):
                pass
        finally:
            self.shutdown()
            worker.join(2.0)
            if threading.current_thread() is threading.main_thread():
                for s, h in old.items():
                    signal.signal(s, h)
        return self.exit_code

    def _run_loop(self):
        gc.disable()  # no collector pauses inside the control loop (the loops allocate no cycles)
        try:
            self.loop()
        except zenoh.ZError:
            pass  # session closed while blocked in recv
        except Exception as exc:  # pragma: no cover - reported, never silent
            if not self.stop.is_set():
                _log(f"snakevhc: {type(self).__name__} failed: {type(exc).__name__}: {exc}")
                self.exit_code = 1
        finally:
            gc.enable()
            self.stop.set()

    def shutdown(self):
        self.stop.set()
        try:
            self.session.close()
        except Exception:
            pass

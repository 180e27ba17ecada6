"""The plant node (simulated robot) and what both nodes share; the controller is in zenoh_controller.

Plant: publishes `state` every period, applies the torques of `cmd`. Lockstep: waits for
the command answering each state (re-sending the state every `retransmit` s meanwhile), so
the run is bit-identical to Simulation. Real time: a wall-clock loop that applies, at each
tick, the latest valid command; zero torque when none arrived within the watchdog time.
E-stop latches zero torque until a reset event; a second controller run is refused while
the first is alive. Bad messages are dropped and counted, never applied.
"""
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
from snakevhc.sim.plant import Plant
from snakevhc.sim.noise import noise_source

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
        r = self.scal[self.n]
        r[0], r[1], r[2], r[3], r[4], r[5] = wall, t, seq, flags, epoch, late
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


class PlantNode(_Node):
    """The simulated robot on the wire (see the module docstring)."""

    def __init__(self, scenario, session, robot="sim", lockstep=False, watchdog=DEFAULT_WATCHDOG,
                 duration=None, with_rates=True, drop_state=0.0, fault_seed=1, record=None,
                 retransmit=0.02, quiet=False, report_every=5.0):
        super().__init__(session, robot)
        self.sc = scenario
        warm = Plant(scenario)  # load the compiled kernels before the clock starts
        warm.apply(np.zeros(scenario.robot.N - 1))
        warm.measure()
        self.plant = Plant(scenario)
        self.N = scenario.robot.N
        self.lockstep = bool(lockstep)
        self.watchdog = float(watchdog)
        self.duration = scenario.duration if duration is None else float(duration)
        self.with_rates = with_rates
        self.drop_state = float(drop_state)
        self.fault_rng = random.Random(fault_seed)
        self.record_path = record
        self.retransmit = float(retransmit)
        self.quiet = quiet
        self.report_every = report_every
        self.epoch = _new_epoch()
        self.seq = 0
        self.stats = LinkStats()
        self.lock = threading.Lock()
        self.estop = False
        self.paused = False
        self.pending = []       # events for the loop: ("reset", sc) / ("step",) / ("noise", dict)
        self.cmd_epoch = None
        self.cmd_seq = -1
        self.last_cmd_arrival = -math.inf
        self.lat_seq = 0
        self.latest_epoch = None
        self.latest = None      # (u, state_seq, arrival perf_counter)
        self.pub_time = np.zeros(4096)
        self.wd_tripped = False
        self.saturated = False
        self.bad_since = False
        self.rec = PeriodRecord(self.N - 1)
        self.late = 0.0
        self.state_buf = b""
        self.wait_since = None
        self.state_pub = _publisher(session, self.keys.state)
        self.cmd_sub = session.declare_subscriber(self.keys.cmd, zenoh.handlers.FifoChannel(1024))
        self.ev_sub = session.declare_subscriber(self.keys.events, self._on_event)
        self.token = session.liveliness().declare_token(self.keys.alive_plant)
        self.ctl_watch = session.liveliness().declare_subscriber(self.keys.alive_controller, self._on_alive,
                                                                 history=True)

    # -- callbacks (Zenoh threads; light work only) --
    def _on_alive(self, sample):
        self.say("controller " + ("present" if sample.kind == zenoh.SampleKind.PUT else "gone (liveliness lost)"))

    def _on_event(self, sample):
        try:
            ev = wire.decode_event(sample.payload.to_bytes())
        except wire.WireError as exc:
            self.stats.bad += 1
            self.say(f"dropped bad event: {exc}")
            return
        name = ev["event"]
        with self.lock:
            if name == "estop":
                self.estop = True
            elif name == "pause":
                self.paused = True
            elif name == "resume":
                self.paused = False
            elif name == "reset":
                self.pending.append(("reset",))
            elif name == "step":
                self.pending.append(("step",))
            elif name == "set":
                self.pending.append(("set", ev.get("values")))
        self.say(f"event {name}" + (" (latched: zero torque until reset)" if name == "estop" else ""))

    def say(self, msg):
        if not self.quiet:
            _log(f"plant[{self.keys.robot}] t={self.plant.t:.3f}: {msg}")

    # -- state out --
    def flags(self) -> int:
        f = wire.LOCKSTEP if self.lockstep else 0
        if self.estop:
            f |= wire.ESTOP
        if self.paused:
            f |= wire.PAUSED
        if self.wd_tripped:
            f |= wire.WATCHDOG_TRIPPED
        if self.saturated:
            f |= wire.SATURATED
        if self.bad_since:
            f |= wire.BAD_INPUT
        if not self.plant.finite():
            f |= wire.DIVERGED
        return f

    def publish_state(self, resend=False):
        if not resend:
            self.seq += 1
            y = self.plant.measure()
            self.state_buf = wire.encode_state_y(self.seq, self.plant.t, self.N, y, self.flags(),
                                                 with_rates=self.with_rates, epoch=self.epoch)
            self.bad_since = False
        if self.drop_state and self.fault_rng.random() < self.drop_state:
            return  # injected fault: this state message is lost
        self.pub_time[self.seq % 4096] = time.perf_counter()
        self.state_pub.put(self.state_buf)

    # -- commands in --
    def accept_cmd(self, sample):
        """The torques of a valid, fresh command sample, else None (dropped and counted)."""
        arrival = time.perf_counter()
        try:
            c = wire.decode_cmd(sample.payload.to_bytes())
            if len(c.u) != self.N - 1:
                raise wire.WireError(f"cmd has {len(c.u)} torques, robot has {self.N - 1} joints")
        except wire.WireError as exc:
            self.stats.bad += 1
            self.bad_since = True
            if self.stats.bad <= 5 or self.stats.bad % 1000 == 0:
                self.say(f"dropped bad cmd ({self.stats.bad} so far): {exc}")
            return None
        if c.state_seq > self.seq or c.state_seq + max(2, int(self.watchdog / self.sc.control_period)) < self.seq:
            self.stats.stale += 1  # answers a state we never sent, or one too old
            return None
        if c.epoch != self.cmd_epoch:
            if self.cmd_epoch is not None and arrival - self.last_cmd_arrival < self.watchdog:
                self.stats.foreign += 1  # a second controller while the first one is alive: refused
                if self.stats.foreign <= 5 or self.stats.foreign % 1000 == 0:
                    self.say(f"refused cmd of another controller run ({self.stats.foreign} so far)")
                return None
            if self.cmd_epoch is not None:
                self.say("new controller run (epoch changed)")
            self.cmd_epoch, self.cmd_seq = c.epoch, -1
        if c.seq <= self.cmd_seq:
            self.stats.duplicate += 1
            return None
        if self.latest is not None and c.state_seq < self.latest[1] and c.epoch == self.latest_epoch:
            self.stats.stale += 1
            return None
        self.cmd_seq = c.seq
        self.last_cmd_arrival = arrival
        self.latest_epoch = c.epoch
        if c.epoch == self.cmd_epoch and c.state_seq > self.lat_seq:  # first answer to that state
            self.lat_seq = c.state_seq
            self.stats.add_latency(arrival - self.pub_time[c.state_seq % 4096])
        if self.wd_tripped:
            self.say(f"command link recovered after watchdog trip; applying commands again")
            self.wd_tripped = False
        return c.u, c.state_seq, arrival

    def _apply(self, u):
        zero = self.estop or self.paused or u is None
        ua = self.plant.apply(np.zeros(self.N - 1) if zero else u)
        self.saturated = (not zero) and bool(np.any(np.abs(u) > self.sc.robot.u_max))
        self.stats.periods += 1
        if self.record_path:
            self.rec.add(time.time(), self.plant.t, self.seq, self.flags(), ua, 0 if zero else (self.latest_epoch or 0),
                         self.late)
        return ua

    def _handle_pending(self):
        with self.lock:
            pend, self.pending = self.pending, []
        stepped = False
        for p in pend:
            if p[0] == "reset":
                self.plant = Plant(self.sc)
                self.estop = False
                self.wd_tripped = False
                self.latest = None
                self.epoch = _new_epoch()
                self.say("reset: t = 0, e-stop cleared, new epoch")
            elif p[0] == "step":
                stepped = True
            elif p[0] == "set" and isinstance(p[1], dict):
                try:
                    keys = {k: v for k, v in p[1].items() if k == "noise" or str(k).startswith("noise.")}
                    if keys:
                        self.sc = self.sc.with_overrides(keys)
                        self.plant.scenario = self.sc
                        self.plant.noise = noise_source(self.sc, start_period=self.plant.k)
                        self.say(f"sensor noise set: {keys}")
                except Exception as exc:
                    self.say(f"refused set event: {exc}")
        return stepped

    def done(self) -> bool:
        return self.plant.t >= self.duration - 1e-12 or not self.plant.finite()

    # -- loops --
    def loop(self):
        mode = "lockstep" if self.lockstep else f"real time at {1 / self.sc.control_period:.0f} Hz"
        self.say(f"running {self.sc.name}, {mode}, watchdog {self.watchdog * 1e3:.0f} ms, "
                 f"{'with' if self.with_rates else 'without'} rates")
        (self.loop_lockstep if self.lockstep else self.loop_realtime)()
        if not self.plant.finite():
            self.say("state diverged: stopped")
            self.exit_code = 3

    def loop_lockstep(self):
        resender = threading.Thread(target=self._resend_loop, daemon=True)
        resender.start()
        while not self.stop.is_set() and not self.done():
            stepped = self._handle_pending()
            if self.paused and not stepped:
                self.publish_state(resend=bool(self.state_buf))
                self.stop.wait(0.02)
                continue
            self.publish_state()
            self.wait_since = time.perf_counter()
            got = None
            while got is None and not self.stop.is_set():
                got = self.accept_cmd(self.cmd_sub.recv())
                if got is not None and got[1] != self.seq:
                    got = None
            self.wait_since = None
            if got is None:
                break
            self.latest = got
            self._apply(got[0])
        self.stop.set()

    def _resend_loop(self):
        """Lockstep: re-send the state while its command is overdue; report the watchdog."""
        last_sent = None
        while not self.stop.wait(0.005):
            ws = self.wait_since
            if ws is None:
                last_sent = None
                continue
            now = time.perf_counter()
            waited = now - ws
            if waited >= self.watchdog and not self.wd_tripped:
                self.wd_tripped = True
                self.stats.watchdog_trips += 1
                self.say(f"watchdog: no command for {self.watchdog * 1e3:.0f} ms (lockstep: waiting, no torque)")
            if waited >= self.retransmit and (last_sent is None or now - last_sent >= self.retransmit):
                last_sent = now
                try:
                    self.publish_state(resend=True)
                except Exception:
                    return

    def loop_realtime(self):
        T = self.sc.control_period
        rx = threading.Thread(target=self._rx_loop, daemon=True)
        rx.start()
        self.publish_state()
        self.say("waiting for the first command (robot time starts with it)")
        while not self.stop.is_set() and self.latest is None:
            self.stop.wait(self.retransmit)
            self.publish_state(resend=True)
        t0 = time.perf_counter()
        k = 0
        last_report = t0
        while not self.stop.is_set() and not self.done():
            k += 1
            target = t0 + k * T
            sleep_until(target)
            now = time.perf_counter()
            self.late = now - target
            if now - target > T:  # we overran a whole period ourselves: re-anchor the clock
                self.stats.missed += int((now - target) / T)
                t0 = now - k * T
            stepped = self._handle_pending()
            if self.paused and not stepped:
                if k % 20 == 0:
                    self.publish_state(resend=True)
                continue
            with self.lock:
                latest = self.latest
            u = None
            # a command is good for `watchdog` seconds after the state it answers was sent
            if latest is not None and now - self.pub_time[latest[1] % 4096] <= self.watchdog:
                u = latest[0]
                if latest[1] != self.seq:
                    self.stats.missed += 1
            else:
                self.stats.missed += 1
                if not self.wd_tripped:
                    self.wd_tripped = True
                    self.stats.watchdog_trips += 1
                    self.say(f"watchdog: no command for {self.watchdog * 1e3:.0f} ms, applying zero torque")
            self._apply(u)
            self.publish_state()
            if self.report_every and now - last_report > self.report_every:
                last_report = now
                s = self.stats.summary()
                self.say(f"latency p50 {s['latency_ms_p50']:.3f} ms p99 {s['latency_ms_p99']:.3f} ms, "
                         f"missed {s['missed']}/{s['periods']}, bad {s['bad']}, stale {s['stale']}")
        self.stop.set()

    def _rx_loop(self):
        try:
            while not self.stop.is_set():
                s = self.cmd_sub.recv()
                got = self.accept_cmd(s)
                if got is not None:
                    with self.lock:
                        self.latest = got
        except zenoh.ZError:
            pass

    def write_record(self):
        """Save per-period rows, the final state and the link statistics (npz)."""
        if self.record_path:
            import json
            self.rec.save(self.record_path, x=self.plant.x, latency=self.stats.lat[:min(self.stats.n_lat, LAT_RING)],
                          stats=json.dumps(self.stats.summary()))

    def serve(self) -> int:
        try:
            code = super().serve()
        finally:
            self.write_record()
            s = self.stats.summary()
            self.say(f"stopped: {s['periods']} periods, latency p50 {s['latency_ms_p50']:.3f} ms p99 "
                     f"{s['latency_ms_p99']:.3f} ms, missed {s['missed']}, bad {s['bad']}, dup {s['duplicate']}, "
                     f"stale {s['stale']}, watchdog trips {s['watchdog_trips']}")
        return code


def __getattr__(name):
    """ControllerNode and friends live in zenoh_controller (imported lazily: no import cycle)."""
    if name in ("ControllerNode", "RunningMetrics", "update_controller"):
        from snakevhc.app.link.zenoh import controller as zenoh_controller
        return getattr(zenoh_controller, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["PlantNode", "ControllerNode", "RunningMetrics", "update_controller", "LinkStats", "sleep_until"]

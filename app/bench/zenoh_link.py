"""`snakevhc bench zenoh`: lockstep periods per second and a 1 kHz real-time loop's latency and misses.

Both run a real plant process and a real controller process on loopback; a bare timer
loop without Zenoh gives the machine's own baseline for holding a 1 kHz tick. Latency is the
plant's state -> command round trip (state put to the arrival of the command answering it);
a miss is a period whose command had not arrived by the next tick (the held one was applied,
or none). Targets: p99 <= 0.5 ms, misses <= 0.1 %, lockstep >= 3000 periods/s.
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pair(tmp: Path, plant_args, seconds_timeout: float):
    ep = f"tcp/127.0.0.1:{_port()}"
    rt = os.environ.get("SNAKEVHC_BENCH_RT_PRIORITY")
    extra = ["--rt-priority", rt] if rt else []
    cli = [sys.executable, "-m", "snakevhc.app.cli"]
    logs = [open(tmp / "plant.log", "w"), open(tmp / "controller.log", "w")]
    plant = subprocess.Popen(cli + ["plant", "paper-circle", "--listen", ep, "--record", str(tmp / "plant.npz"),
                                    *plant_args, *extra], stdout=logs[0], stderr=logs[0])
    ctl = subprocess.Popen(cli + ["controller", "paper-circle", "--connect", ep, "--record", str(tmp / "ctl.npz"), *extra],
                           stdout=logs[1], stderr=logs[1])
    try:
        plant.wait(seconds_timeout)
    finally:
        for p in (plant, ctl):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    if plant.returncode != 0:
        raise RuntimeError(f"plant exited with {plant.returncode}: {(tmp / 'plant.log').read_text()[-2000:]}")
    return np.load(tmp / "plant.npz"), np.load(tmp / "ctl.npz")


def bench_lockstep(seconds_sim: float) -> dict:
    """Periods per second of the lockstep loop (plant waits for each command)."""
    with tempfile.TemporaryDirectory() as t:
        d, c = _pair(Path(t), ["--lockstep", "--duration", str(seconds_sim)], 120 + 2 * seconds_sim)
    wall = d["wall"]
    skip = min(200, len(wall) // 10)  # first periods include connection set-up
    rate = (len(wall) - 1 - skip) / (wall[-1] - wall[skip])
    lat = d["latency"][skip:] * 1e3
    return dict(periods=int(len(wall)), periods_per_s=float(rate),
                round_trip_ms_p50=float(np.percentile(lat, 50)), round_trip_ms_p99=float(np.percentile(lat, 99)))


def bench_realtime(seconds: float) -> dict:
    """A real-time 1 kHz loop: round-trip latency percentiles and the share of missed deadlines."""
    with tempfile.TemporaryDirectory() as t:
        d, c = _pair(Path(t), ["--duration", str(seconds)], 120 + 2 * seconds)
    st, cs = json.loads(str(d["stats"])), json.loads(str(c["stats"]))
    lat = d["latency"] * 1e3
    wall = d["wall"]
    return dict(seconds=float(seconds), periods=int(st["periods"]), wall_s=float(wall[-1] - wall[0]),
                latency_ms_p50=float(np.percentile(lat, 50)), latency_ms_p99=float(np.percentile(lat, 99)),
                latency_ms_p999=float(np.percentile(lat, 99.9)), latency_ms_max=float(lat.max()),
                missed=int(st["missed"]), miss_share=float(st["missed"] / max(1, st["periods"])),
                watchdog_trips=int(st["watchdog_trips"]),
                controller_compute_ms_p50=float(cs["latency_ms_p50"]), controller_compute_ms_p99=float(cs["latency_ms_p99"]),
                controller_states_lost=int(cs["missed"]))


def bench_timer(seconds: float, period: float = 1e-3) -> dict:
    """Baseline: the same wall-clock tick with no work and no Zenoh (how well this machine keeps 1 kHz)."""
    from snakevhc.app.link.zenoh.plant import sleep_until
    n = int(seconds / period)
    late = np.empty(n)
    t0 = time.perf_counter()
    for k in range(n):
        target = t0 + (k + 1) * period
        sleep_until(target)
        late[k] = time.perf_counter() - target
    return dict(periods=n, late_ms_p50=float(np.percentile(late, 50) * 1e3),
                late_ms_p99=float(np.percentile(late, 99) * 1e3), late_ms_max=float(late.max() * 1e3),
                late_over_period_share=float(np.mean(late > period)))


def bench_main(args) -> dict:
    """Run both benchmarks (args.quick: 2 s lockstep, 5 s real time; else 10 s and 60 s)."""
    quick = bool(getattr(args, "quick", False))
    out = {"lockstep": bench_lockstep(2.0 if quick else 10.0),
           "realtime": bench_realtime(5.0 if quick else 60.0),
           "timer_baseline": bench_timer(2.0 if quick else 10.0)}
    ls, rt = out["lockstep"], out["realtime"]
    out["targets"] = dict(lockstep_periods_per_s=3000, latency_ms_p99=0.5, miss_share=0.001,
                          met=bool(ls["periods_per_s"] >= 3000 and rt["latency_ms_p99"] <= 0.5
                                   and rt["miss_share"] <= 0.001))
    if not getattr(args, "json", False):
        print(f"lockstep: {ls['periods_per_s']:.0f} periods/s over {ls['periods']} periods "
              f"(round trip p50 {ls['round_trip_ms_p50']:.3f} ms, p99 {ls['round_trip_ms_p99']:.3f} ms)")
        print(f"real time 1 kHz, {rt['seconds']:.0f} s: state->command latency p50 {rt['latency_ms_p50']:.3f} ms, "
              f"p99 {rt['latency_ms_p99']:.3f} ms, p99.9 {rt['latency_ms_p999']:.3f} ms; missed "
              f"{rt['missed']}/{rt['periods']} ({100 * rt['miss_share']:.2f} %), watchdog trips {rt['watchdog_trips']}")
        print(f"controller compute p50 {rt['controller_compute_ms_p50']:.3f} ms, p99 "
              f"{rt['controller_compute_ms_p99']:.3f} ms; targets met: {out['targets']['met']}")
        tb = out["timer_baseline"]
        print(f"baseline 1 kHz tick without Zenoh: late p50 {tb['late_ms_p50']:.3f} ms, p99 {tb['late_ms_p99']:.3f} ms, "
              f"max {tb['late_ms_max']:.1f} ms, {100 * tb['late_over_period_share']:.2f} % of ticks over a period late")
    return out

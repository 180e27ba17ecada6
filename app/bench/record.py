"""``snakevhc bench record``: what a full-rate MCAP recording costs the headless loop.

Measured side by side in one run on the paper circle (N = 10, 1 kHz): the headless loop
(``simulate``), the same run recorded with the writer in a background process (the loop's
wall time until its last period, the wait for the writer to finish the file, the total),
and with the writer in the loop's own process (the honest cost of writing 1 kHz JSON in
Python). Wall times on a loaded machine mostly measure the load: the CPU time of the loop's
process (the writer's process not counted) is the cost the recording adds to the loop
itself. Also the file size and messages per channel, the 600 s size (measured in a full
run, extrapolated from the shorter run with --quick), and the wall time of a 60 s shadow run.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time

from snakevhc.app.bench.timing import report
from snakevhc.app.record.reader import open_recording
from snakevhc.app.record.session import record_run
from snakevhc.app.record.shadow import shadow_run
from snakevhc.app.runtime.simulation import Simulation, simulate
from snakevhc.app.scenario import load_scenario


def _scenario(duration):
    return load_scenario("paper-circle", [f"duration={duration}", f"window_start={duration / 2}"])


def bench_record(quick: bool = False) -> dict:
    """The figures (see the module docstring)."""
    dur = 20.0 if quick else 60.0
    reps = 2 if quick else 3
    sc = _scenario(dur)
    simulate(_scenario(1.0))  # compiled kernels loaded
    tmp = tempfile.mkdtemp(prefix="snakevhc-bench-record-")
    path = os.path.join(tmp, "run.mcap")
    record_run(_scenario(1.0), path, background=False)  # the capturing kernel loaded
    base, loop, total, inproc, base_cpu, loop_cpu = [], [], [], [], [], []
    for _ in range(reps):  # interleaved, so machine load hits both alike
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(sc)
        base.append(time.perf_counter() - t0)
        base_cpu.append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        res = record_run(sc, path, background=True)
        total.append(time.perf_counter() - t0)
        loop_cpu.append(time.process_time() - c0)  # this process only: the loop's own work, not the writer's
        loop.append(res.wall_s)
    t0 = time.perf_counter()
    record_run(sc, path, background=False)
    inproc.append(time.perf_counter() - t0)
    rec = open_recording(path)
    size = os.path.getsize(path)
    out = {
        "scenario": "paper-circle", "robot_s": dur, "periods": sc.n_periods, "reps": reps,
        "headless_s": statistics.median(base),
        "recorded_loop_s": statistics.median(loop),
        "recorded_total_s": statistics.median(total),
        "inprocess_total_s": inproc[0],
        "headless_cpu_s": statistics.median(base_cpu),
        "recorded_loop_cpu_s": statistics.median(loop_cpu),
        "messages": {k: c.count for k, c in rec.channels.items()},
        "size_mb": size / 1e6,
    }
    out["loop_slowdown"] = out["recorded_loop_s"] / out["headless_s"] - 1.0
    out["loop_cpu_overhead"] = out["recorded_loop_cpu_s"] / out["headless_cpu_s"] - 1.0
    out["total_ratio"] = out["recorded_total_s"] / out["headless_s"]
    out["inprocess_ratio"] = out["inprocess_total_s"] / out["headless_s"]
    out["writer_us_per_period"] = 1e6 * (out["inprocess_total_s"] - out["headless_s"]) / sc.n_periods
    if quick:
        out["size_600s_mb"] = out["size_mb"] * 600.0 / dur
        out["size_600s_measured"] = False
    else:
        sc600 = _scenario(600.0)
        t0 = time.perf_counter()
        record_run(sc600, path, background=True)
        out["record_600s_total_s"] = time.perf_counter() - t0
        out["size_600s_mb"] = os.path.getsize(path) / 1e6
        out["size_600s_measured"] = True
        out["messages_600s"] = {k: c.count for k, c in open_recording(path).channels.items()}
    os.remove(path)
    os.rmdir(tmp)
    # the shadow run: 60 s of robot time ahead of a live run (at t = 20 s) with a proposed gain change
    live = Simulation(_scenario(600.0))
    live.advance(20_000)
    shadow_run(live, {"gains.K_tran": 1.0}, 1.0)
    t0 = time.perf_counter()
    pred = shadow_run(live, {"gains.K_tran": 1.0}, 60.0)
    out["shadow_60s_wall_s"] = time.perf_counter() - t0
    out["shadow_ok"] = pred.ok
    out["load_avg_1min"] = os.getloadavg()[0]
    return out


def show(r: dict) -> None:
    """The figures as text."""
    print(f"paper circle, {r['robot_s']:g} s at 1 kHz ({r['periods']} periods), median of {r['reps']}, "
          f"load average {r['load_avg_1min']:.1f}:")
    print(f"  headless loop                      {r['headless_s']:.3f} s")
    print(f"  recorded, background writer: loop  {r['recorded_loop_s']:.3f} s "
          f"({100 * r['loop_slowdown']:+.1f}% vs headless)")
    print(f"  CPU time of the loop's process     {r['headless_cpu_s']:.3f} s headless, "
          f"{r['recorded_loop_cpu_s']:.3f} s recorded ({100 * r['loop_cpu_overhead']:+.1f}%; the writer's "
          f"process not counted)")
    print(f"  recorded, background writer: file  {r['recorded_total_s']:.3f} s total "
          f"({r['total_ratio']:.1f}x headless)")
    print(f"  recorded, writer in the loop       {r['inprocess_total_s']:.3f} s "
          f"({r['inprocess_ratio']:.1f}x headless; {r['writer_us_per_period']:.1f} us of writing per period)")
    print(f"  messages {r['messages']}, {r['size_mb']:.1f} MB")
    how = "measured" if r["size_600s_measured"] else "extrapolated"
    extra = f", written in {r['record_600s_total_s']:.1f} s" if r.get("record_600s_total_s") else ""
    print(f"  600 s recording: {r['size_600s_mb']:.0f} MB ({how}{extra})")
    sw = r["shadow_60s_wall_s"]
    print(f"shadow run, 60 s of robot time from t = 20 s, K_tran 0.6 -> 1.0: {sw:.3f} s wall "
          f"({60.0 / sw:.0f}x real time)")


def bench_main(args) -> dict:
    """Entry point of ``snakevhc bench record``."""
    return report(args, bench_record, show)

"""The headless commands: run a scenario, reproduce the paper's tables."""
from __future__ import annotations

import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from snakevhc.app.runtime.engine import REC_NAMES
from snakevhc.app.runtime.simulation import simulate
from snakevhc.app.scenario import ScenarioError, load_scenario

EXIT_DIVERGED = 3


class ProgressBar:
    """A one-line progress bar on a terminal (stderr); silent when piped."""

    def __init__(self, label: str, stream=sys.stderr):
        self.stream = stream
        self.on = stream.isatty()
        self.label = label
        self.t0 = time.perf_counter()

    def __call__(self, frac: float):
        if not self.on:
            return
        n = int(30 * frac)
        el = time.perf_counter() - self.t0
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * frac:5.1f}% {el:6.1f} s")
        self.stream.flush()

    def close(self):
        if self.on:
            self.stream.write("\r" + " " * 70 + "\r")
            self.stream.flush()


def result_dict(res) -> dict:
    """The JSON object of a run: P1-P4, window_s, sim_s, wall_s, and the status."""
    m = res.metrics if res.ok else None  # a diverged run has no meaningful metrics
    d = {k: (None if m is None else getattr(m, k)) for k in ("P1", "P2", "P3", "P4", "rms_dist")}
    d = {k: (v if v is None or math.isfinite(v) else None) for k, v in d.items()}
    d.update(window_s=None if m is None else list(m.window_s), sim_s=res.t_stop, wall_s=res.wall_s,
             status="ok" if res.ok else "diverged", message=res.message,
             scenario=res.scenario.name, h_units=res.scenario.path.h_units)
    if res.records.shape[0] and res.records[:, REC_NAMES.index("end_passed")].any():
        i = int(np.argmax(res.records[:, REC_NAMES.index("end_passed")] > 0))
        d["end_passed_at_s"] = float(res.records[i, 0])
    return d


def write_records(path: str, res, every: int):
    """Write the run's per-period records (every ``every``-th) to .npz or .csv."""
    rec = res.records[::max(1, every)]
    if path.endswith(".npz"):
        np.savez_compressed(path, columns=np.array(REC_NAMES), records=rec,
                            scenario_toml=np.array(res.scenario.to_toml()),
                            metrics=np.array(json.dumps(result_dict(res))))
    elif path.endswith(".csv"):
        np.savetxt(path, rec, delimiter=",", header=",".join(REC_NAMES), comments="", fmt="%.10g")
    else:
        raise ScenarioError(f"--out must end in .npz or .csv, got {path!r}")


def cmd_run(args) -> int:
    """``snakevhc run SCENARIO``."""
    sc = load_scenario(args.scenario, args.overrides)
    if args.out and not args.out.endswith((".npz", ".csv", ".mcap")):
        raise ScenarioError(f"--out must end in .npz, .csv or .mcap, got {args.out!r}")
    bar = ProgressBar(sc.name)
    if args.out and args.out.endswith(".mcap"):  # every period, events and scenario: app.record
        from snakevhc.app.record.session import record_run
        res = record_run(sc, args.out, progress=bar)
    else:
        res = simulate(sc, progress=bar)
    bar.close()
    d = result_dict(res)
    if args.out and not args.out.endswith(".mcap"):
        write_records(args.out, res, args.every)
    if args.json:
        print(json.dumps(d))
    else:
        print(f"scenario {sc.name}: {sc.description}")
        if not res.ok:
            print(f"DIVERGED: {res.message}")
        if res.metrics and res.ok:
            m = res.metrics
            print(f"P1 (RMS h, {m.window_s[0]:g}-{m.window_s[1]:g} s) = {m.P1:.6g} {sc.path.h_units}")
            print(f"P2 (settling time)          = {m.P2:.6g} s")
            print(f"P3 (peak joint torque)      = {m.P3:.6g} Nm")
            print(f"P4 (RMS torque norm)        = {m.P4:.6g} Nm")
            print(f"RMS distance to the path    = {m.rms_dist:.6g} m")
        if "end_passed_at_s" in d:
            print(f"the end of the open path was passed at t = {d['end_passed_at_s']:.3f} s")
        print(f"simulated {res.t_stop:.3f} s in {res.wall_s:.2f} s wall")
    if not res.ok:
        print(f"snakevhc: {res.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


# ---- reproduce Table III / IV -------------------------------------------------------------

PAPER_TABLE3 = {
    "0": (0.1, 47.2895, 2.775, 0.2887),
    "1": (0.1071, 48.6097, 2.9136, 1.9076),
    "2": (0.2056, 47.4095, 11.8068, 3.2157),
    "3": (0.1, 47.2895, 2.6894, 0.2708),
}
PAPER_TABLE4 = {
    "VHC-0": (0.0015, 58.3691, 0.5962, 0.2345), "PD-0": (0.0015, 58.3691, 2.7307, 0.2717),
    "VHC-1": (0.0054, 60.0858, 3.4265, 1.8731), "PD-1": (0.0143, 63.5193, 3.9407, 1.9034),
    "VHC-2": (0.0095, 58.3702, 4.2266, 0.3764), "PD-2": (0.0161, 64.8069, 12.1186, 1.6271),
    "VHC-3": (0.0015, 58.4022, 1.2062, 0.2345), "PD-3": (0.0015, 58.3691, 2.7307, 0.2717),
}
TEST_OVERRIDES = {
    "0": [],
    "1": ["noise.sigma_theta=0.07"],
    "2": ["noise.sigma_p=0.1"],
    "3": ["model.friction_scale=0.9"],
}
NOISY = {"1", "2"}
NOTES = {
    "table3": ("Test 1/2 noise: Gaussian, drawn once per control period (noise.hold = 0) and added to "
               "theta (Test 1) or p (Test 2) in the feedback only; the paper does not state its noise "
               "model, and Test 2's torques depend strongly on it (see the errata)."),
    "table4": ("The line tests start from theta(0) = 0, p(0) = (-4, 1) (not given in the paper). "
               "Not reproduced: the peak torques P3 (both are the t = 0 transient here) and VHC-0's "
               "settling time (the paper's equals PD-0's to four decimals)."),
}


def _one(job):
    name, overrides, seed, duration = job
    ov = list(overrides) + [f"seed={seed}"]
    if duration is not None:
        ov += [f"duration={duration}", f"window_start={duration / 2}"]
    res = simulate(load_scenario(name, ov))
    m = res.metrics
    return (m.P1, m.P2, m.P3, m.P4, res.ok)


def reproduce(table: str, seeds: int = 10, jobs: int = 0, duration=None) -> dict:
    """Run the tests of Table III or IV; returns {test: {"ours": [...], "paper": [...], "runs": n}}."""
    if table == "table3":
        cases = {t: ("paper-circle", TEST_OVERRIDES[t], t) for t in PAPER_TABLE3}
        paper = PAPER_TABLE3
    else:
        cases = {}
        for t in "0123":
            cases[f"VHC-{t}"] = ("paper-line", TEST_OVERRIDES[t], t)
            cases[f"PD-{t}"] = ("paper-line-pd", TEST_OVERRIDES[t], t)
        paper = PAPER_TABLE4
    work, owner = [], []
    for key, (name, ov, t) in cases.items():
        n = seeds if t in NOISY else 1
        for s in range(n):
            work.append((name, ov, s, duration))
            owner.append(key)
    jobs = jobs or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        results = list(ex.map(_one, work))
    out = {}
    for key in cases:
        rows = [r for r, o in zip(results, owner) if o == key]
        arr = np.array([r[:4] for r in rows], float)
        out[key] = {"ours": [float(v) for v in arr.mean(axis=0)], "paper": list(paper[key]),
                    "runs": len(rows), "all_ok": all(r[4] for r in rows)}
    return {"table": table, "results": out, "note": NOTES[table]}


def cmd_reproduce(args) -> int:
    """``snakevhc reproduce table3|table4``."""
    t0 = time.perf_counter()
    rep = reproduce(args.table, args.seeds, args.jobs, args.duration)
    rep["wall_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(rep))
        return 0
    title = "Table III (circle)" if args.table == "table3" else "Table IV (straight line)"
    print(f"{title}: ours (mean over runs) vs the paper")
    print(f"{'test':8s} {'runs':>4s} | {'P1':>9s} {'paper':>8s} | {'P2 [s]':>8s} {'paper':>8s} | "
          f"{'P3 [Nm]':>8s} {'paper':>8s} | {'P4 [Nm]':>8s} {'paper':>8s}")
    for key, r in rep["results"].items():
        o, p = r["ours"], r["paper"]
        flag = "" if r["all_ok"] else "  (a run diverged)"
        print(f"{key:8s} {r['runs']:4d} | {o[0]:9.4g} {p[0]:8.4g} | {o[1]:8.4g} {p[1]:8.4g} | "
              f"{o[2]:8.4g} {p[2]:8.4g} | {o[3]:8.4g} {p[3]:8.4g}{flag}")
    print(f"note: {rep['note']}")
    print(f"P1, P4 over the second half of the run; {rep['wall_s']:.1f} s wall")
    return 0

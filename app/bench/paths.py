"""Benchmark of drawn paths: closed-loop period cost with a 200-point drawn path vs the paper's
circle (same run, interleaved), and the kernel's warm / cold query cost."""
from __future__ import annotations

import json
import time

import numpy as np

from snakevhc.app.bench.timing import per_call_us, report
from snakevhc.app.runtime.simulation import Simulation
from snakevhc.app.scenario import from_dict, load_scenario
from snakevhc.control.paths import HINT_SIZE, KIND_SPLINE, path_eval

# a hand-drawn concave loop (about 5.5 m x 3.5 m), resampled to 200 points like a mouse stroke
KIDNEY = [[2.5, 0.0], [2.2, 1.2], [1.0, 1.8], [-0.5, 1.6], [-1.8, 1.8], [-2.8, 1.0], [-2.9, -0.4], [-2.0, -1.5],
          [-0.5, -1.7], [0.3, -1.3], [1.2, -1.5], [2.2, -1.1]]


def drawn_points(n: int = 200, jitter: float = 0.0) -> list:
    """n points evenly spaced along the kidney loop, with ``jitter`` [m] of hand noise."""
    from snakevhc.control.paths import PointsPath
    S = PointsPath(KIDNEY, True).sample(n + 1)[:-1]
    S = S + np.random.default_rng(7).normal(0.0, jitter, S.shape)
    return S.tolist()


VARIANTS = (("200 points", 0.0, 0.0), ("200 points, 5 mm jitter", 0.005, 0.0),
            ("200 points, 5 mm jitter, smoothing 1 cm", 0.005, 0.01))


def bench_paths(quick: bool = False) -> dict:
    """Period cost [us] of circle vs drawn path in the approach (from t = 0) and in steady state."""
    n = 5000 if quick else 20000
    rounds = 3 if quick else 5
    circ = load_scenario("paper-circle")
    out = {}
    for name, jitter, sm in VARIANTS:
        drawn = from_dict({"name": "drawn", "path": {"kind": "points", "points": drawn_points(200, jitter),
                                                     "closed": True, "smoothing": sm},
                           "initial": {"theta": 1.57, "p": [4.0, 0.0]}})
        r = {"segments": int(drawn.path.data()[1]), "min_radius_m": drawn.path.min_radius_of_curvature}
        for phase, settle in (("approach", 10), ("steady", 30000 if quick else 150000)):
            sims = [Simulation(circ), Simulation(drawn)]
            for s_ in sims:
                s_.advance(settle)
            c, d = [], []
            for _ in range(rounds):  # interleaved so that machine load hits both alike
                c.append(per_call_us(sims[0].advance, n))
                d.append(per_call_us(sims[1].advance, n))
            r[phase] = {"circle_us": float(np.median(c)), "drawn_us": float(np.median(d)),
                        "ratio": float(np.median(d) / np.median(c))}
        # the kernel alone: warm queries along the steady trajectory, and cold (global) ones
        P = Simulation(drawn).advance(200000)[100000:, 4:6].copy()
        drawn.path.distance(P[:10])
        t0 = time.perf_counter()
        drawn.path.distance(P)
        r["warm_query_us"] = (time.perf_counter() - t0) / len(P) * 1e6
        data, v = drawn.path.data(), np.zeros(6)
        hint = np.zeros(HINT_SIZE)
        t0 = time.perf_counter()
        for q in P[:2000]:
            path_eval(KIND_SPLINE, data, hint, q[0], q[1], v)
        t_warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        for q in P[:2000]:
            hint[:] = 0.0
            path_eval(KIND_SPLINE, data, hint, q[0], q[1], v)
        r["cold_query_extra_us"] = (time.perf_counter() - t0 - t_warm) / 2000 * 1e6
        out[name] = r
    return out


def show(res: dict) -> None:
    """The figures as text."""
    for name, r in res.items():
        print(f"{name}: {r['segments']} cubic segments, min radius {r['min_radius_m']:.2f} m")
        for ph in ("approach", "steady"):
            q = r[ph]
            print(f"  {ph:9s} period: circle {q['circle_us']:.2f} us, drawn {q['drawn_us']:.2f} us, "
                  f"ratio {q['ratio']:.3f} (target <= 1.5)")
        print(f"  kernel: {r['warm_query_us']:.3f} us per warm query, a cold (global) one "
              f"{r['cold_query_extra_us']:.2f} us more")


def bench_main(args) -> dict:
    """Entry point (``python -m snakevhc.app.bench.paths``; proposed ``snakevhc bench paths``)."""
    return report(args, bench_paths, show)


if __name__ == "__main__":  # pragma: no cover
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    r = bench_main(a)
    if a.json:
        print(json.dumps(r))

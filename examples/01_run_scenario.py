"""Run a built-in scenario from Python and print its metrics P1-P4 (section IX).

    python examples/01_run_scenario.py [SCENARIO] [DURATION_S]

Shows: load_scenario with --set-style overrides, simulate() streaming its metrics without
keeping records (keep_every=None), and the RunResult fields.
"""
import sys

from snakevhc.app.runtime.simulation import simulate
from snakevhc.app.scenario import load_scenario

name = sys.argv[1] if len(sys.argv) > 1 else "paper-circle"
duration = sys.argv[2] if len(sys.argv) > 2 else "600"

sc = load_scenario(name, [f"duration={duration}"])  # the metrics window follows: second half
res = simulate(sc, keep_every=None)
m = res.metrics
print(f"{sc.name}: {res.message}, {res.t_stop:g} s simulated in {res.wall_s:.1f} s")
print(f"P1 = {m.P1:.6g} {sc.path.h_units} (RMS h over {m.window_s[0]:g}-{m.window_s[1]:g} s)")
print(f"P2 = {m.P2:.6g} s   P3 = {m.P3:.6g} N m   P4 = {m.P4:.6g} N m")

"""Build a path from a few points and let the snake follow it.

    python examples/02_path_from_points.py [DURATION_S]

Shows: a scenario as a plain dict (the TOML tables), a closed spline through hand-placed
points ([path] kind = "points"), and reading per-period records by field name
(app.runtime.fields) from every 100th period kept.
"""
import sys

import numpy as np

from snakevhc.app.runtime.fields import REC
from snakevhc.app.runtime.simulation import simulate
from snakevhc.app.scenario import from_dict

duration = float(sys.argv[1]) if len(sys.argv) > 1 else 300.0

scenario = from_dict({
    "name": "my-loop",
    "duration": duration,
    "path": {"kind": "points", "closed": True,
             "points": [[2.0, 0.0], [1.0, 1.5], [-1.0, 1.5], [-2.0, 0.0], [-1.0, -1.5], [1.0, -1.5]]},
    "initial": {"p": [3.0, 0.0]},
})
res = simulate(scenario, keep_every=100)
R = res.records
dist = scenario.path.distance(R[:, [REC["px"], REC["py"]]])
print(f"{scenario.name}: {res.message}; {len(R)} records kept of {scenario.n_periods}")
print(f"distance to the path: {dist[0]:.3f} m at t = 0, {dist[-1]:.3f} m at t = {R[-1, REC['t']]:g} s")
print(f"RMS distance over the second half: {res.metrics.rms_dist:.4f} m; P2 = {res.metrics.P2:.4g} s")
print(f"mean speed along the head: {np.mean(R[:, REC['v_t']]):.3f} m/s")

"""``snakevhc bench sweep``: a sweep's throughput on a local Dask cluster of one worker per core
vs one worker, in the same run; per-task overhead vs the run's own compute; the one-time
compile cost of a worker with an empty numba cache and the cost of loading the shared cache."""
from __future__ import annotations

import os
import tempfile
import time

from snakevhc.app.bench.timing import report
from snakevhc.app.sweep.engine import cores, dask_client, run_distributed, warm_workers
from snakevhc.app.sweep.tasks import make_tasks


def _tasks(n: int, duration: float):
    pts = [(f"gains.K_tran={0.3 + 0.1 * i!r}",) for i in range(n)]
    return make_tasks("paper-circle", pts, seeds=(0,), fixed=("noise.sigma_theta=0.07",), duration=duration)


def _sweep(client, tasks) -> dict:
    t0 = time.perf_counter()
    rows = run_distributed(client, tasks)
    wall = time.perf_counter() - t0
    compute = sum(r["wall_s"] for r in rows)
    return {"wall_s": wall, "compute_s": compute, "tasks_per_s": len(tasks) / wall, "rows": rows}


def bench_sweep(quick: bool = False) -> dict:
    """The figures of ``snakevhc bench sweep`` (see the README)."""
    n, duration = (8, 60.0) if quick else (24, 60.0)
    n_cores = cores()
    tasks = _tasks(n, duration)
    out = {"tasks": n, "run_s": duration, "cores": n_cores, "load_before": list(os.getloadavg())}
    with tempfile.TemporaryDirectory() as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        with dask_client(workers=1, env=env) as c1:
            out["compile_cold_s"] = list(warm_workers(c1).values())[0]   # empty cache: numba compiles
            one = _sweep(c1, tasks)
        with dask_client(workers=n_cores, env=env) as cn:
            out["warm_from_shared_cache_s"] = list(warm_workers(cn).values())   # cache filled above: load only
            many = _sweep(cn, tasks)
    same = all(a[k] == b[k] for a, b in zip(one.pop("rows"), many.pop("rows")) for k in ("P1", "P4", "rms_dist"))
    out.update(one_worker=one, local_cluster=many, speedup=many["tasks_per_s"] / one["tasks_per_s"],
               identical_metrics=same, load_after=list(os.getloadavg()))
    # overhead: the one-worker sweep's wall beyond the runs' own compute, per task, vs that compute
    out["overhead_per_task_s"] = (one["wall_s"] - one["compute_s"]) / n
    out["overhead_fraction"] = (one["wall_s"] - one["compute_s"]) / one["compute_s"]
    out["overhead_fraction_cluster"] = (many["wall_s"] * n_cores - many["compute_s"]) / many["compute_s"]
    return out


def show(r: dict) -> None:
    """The figures as text."""
    print(f"{r['tasks']} runs of {r['run_s']:g} s robot time (paper circle, sigma_theta = 0.07), "
          f"{r['cores']} cores, load average {r['load_before'][0]:.2f} before / {r['load_after'][0]:.2f} after")
    for name in ("one_worker", "local_cluster"):
        s = r[name]
        print(f"  {name:14s} {s['wall_s']:7.2f} s wall  {s['tasks_per_s']:6.2f} runs/s  "
              f"(runs' own compute {s['compute_s']:.2f} s)")
    print(f"  speedup {r['speedup']:.2f}x with {r['cores']} workers (target >= 1.8x on 2 idle cores); "
          f"metrics identical: {r['identical_metrics']}")
    print(f"  per-task overhead {r['overhead_per_task_s'] * 1e3:.1f} ms = {100 * r['overhead_fraction']:.2f} % "
          f"of the run's compute (one worker; {100 * r['overhead_fraction_cluster']:.2f} % over the cluster)")
    print(f"  one-time compile per worker (empty numba cache): {r['compile_cold_s']:.1f} s; "
          f"loading the shared cache: {', '.join(f'{x:.2f}' for x in r['warm_from_shared_cache_s'])} s")


def bench_main(args) -> dict:
    """Entry point of ``snakevhc bench sweep``."""
    return report(args, bench_sweep, show)

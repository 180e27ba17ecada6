"""Sweeps and tuning on a real Dask LocalCluster of 2 worker processes: bit-identical to serial runs,
a worker killed mid-sweep has its tasks rerun, tune beats the paper's gains and its replay command
reproduces the reported numbers."""
import json
import math
import os
import re
import subprocess
import sys

import psutil
import pytest

from snakevhc.app.sweep.engine import dask_client, run_distributed, run_serial, warm_workers
from snakevhc.app.sweep.grid import grid_points, parse_grid
from snakevhc.app.sweep.table import aggregate, task_rows
from snakevhc.app.sweep.tasks import METRICS, make_tasks

NOISY = ("noise.sigma_theta=0.07",)  # the seed matters


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        warm = warm_workers(c)
        assert len(warm) == 2
        yield c


def _same(a, b):
    return all((a[k] == b[k]) or (math.isnan(a[k]) and math.isnan(b[k])) for k in METRICS) and \
        a["status"] == b["status"] and a["t_stop"] == b["t_stop"]


def test_sweep_equals_serial_bit_for_bit_and_reports_divergence(client):
    axes = [parse_grid("gains.K_P=10,1e5"), parse_grid("gains.K_tran=0.6,1.2")]
    tasks = make_tasks("paper-circle", grid_points(axes), seeds=(0, 1), fixed=NOISY, duration=3.0)
    seen = []
    dist = run_distributed(client, tasks, on_result=lambda i, r: seen.append(i))
    assert sorted(seen) == list(range(len(tasks)))
    ser = run_serial(tasks)
    assert all(_same(a, b) for a, b in zip(dist, ser))
    assert dist[0]["P1"] != dist[1]["P1"]  # seeds 0 and 1 differ: the noise is really there
    pts = aggregate(task_rows(tasks, dist, [a.key for a in axes]), [a.key for a in axes])
    assert [p["diverged"] for p in pts] == [0, 0, 2, 2]
    assert all("ran away" in p["status"] for p in pts[2:])


def test_killed_worker_tasks_are_rerun(client):
    tasks = make_tasks("paper-circle", [(f"gains.K_tran={k}",) for k in (0.4, 0.6, 0.8, 1.0)], seeds=(0, 1),
                       fixed=NOISY, duration=20.0)
    pids = client.run(os.getpid)
    killed = []

    def on_result(i, row):
        if killed:
            return
        busy = [w for w, ts in client.processing().items() if ts and w in pids]
        if busy:  # kill, for real, a worker process that holds a task right now
            psutil.Process(pids[busy[0]]).kill()
            killed.append(busy[0])

    rows = run_distributed(client, tasks, on_result=on_result)
    assert killed, "no worker was busy to kill"
    assert all(r is not None for r in rows)
    ser = run_serial(tasks)
    assert all(_same(a, b) for a, b in zip(rows, ser))
    assert not psutil.pid_exists(pids[killed[0]]) or psutil.Process(pids[killed[0]]).status() == "zombie"
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it


def _snakevhc(*args, timeout=300):
    r = subprocess.run([sys.executable, "-m", "snakevhc.app.cli", *args], capture_output=True, text=True,
                       timeout=timeout)
    return r


def test_tune_beats_paper_gains_and_the_replay_command_reproduces():
    """Friction 30 % below the controller's belief: a 6-trial robust search over K_tran and v finds
    gains with a lower rms_dist than Table II's; its printed command gives the printed numbers."""
    r = _snakevhc("tune", "paper-circle", "--vary", "gains.K_tran=0.1:2", "--vary", "gains.v=0.03:0.09",
                  "--objective", "rms_dist,P4", "--constraint", "P3<=7", "--trials", "6",
                  "--perturb", "model.friction_scale=0.7", "--duration", "60", "--workers", "2")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    base = float(re.search(r"baseline .*?rms_dist = ([0-9.eE+-]+)", out).group(1))
    reps = re.findall(r"^  (snakevhc run .*?)    # rms_dist = (\S+), P4 = (\S+)$", out, re.M)
    assert reps, out
    best = min(reps, key=lambda x: float(x[1]))
    assert float(best[1]) < base, out
    assert "model.friction_scale=0.7" in best[0] and "gains.K_tran=" in best[0]
    rr = _snakevhc(*best[0].split()[1:], "--json")
    assert rr.returncode == 0, rr.stderr
    got = json.loads(rr.stdout)
    assert repr(got["rms_dist"]) == best[1].rstrip(",") and repr(got["P4"]) == best[2]


def test_sweep_cli_writes_table_and_heatmap(tmp_path):
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    r = _snakevhc("sweep", "paper-circle", "--grid", "gains.K_tran=0.2:1.2:2", "--grid", "gains.v=0.03,0.09",
                  "--seeds", "2", "--set", "noise.sigma_theta=0.07", "--duration", "2", "--workers", "1",
                  "--out", str(out), "--heatmap", str(png), "--metric", "P4")
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert len(d["runs"]) == 8 and len(d["points"]) == 4
    assert {"gains.K_tran", "gains.v", "perturbation", "command", "P1", "status"} <= set(d["runs"][0])
    assert all(p["runs"] == 2 and p["P4_worst"] >= p["P4_mean"] for p in d["points"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "8 runs (4 points x 1 perturbations x 2 seeds), 0 diverged" in r.stdout




def test_tune_prunes_hopeless_runs_explicitly(client):
    """Optuna's pruners do not take multi-objective studies: the |h| rule stops the runs itself."""
    from snakevhc.app.sweep.grid import parse_range
    from snakevhc.app.sweep.tasks import PruneRule
    from snakevhc.app.sweep.tune import TuneSpec, tune
    spec = TuneSpec("paper-circle", [parse_range("gains.K_tran=0.3:1")], ["rms_dist", "P4"], seeds=(0, 1),
                    fixed=NOISY, duration=4.0, trials=3, rule=PruneRule(chunk_s=1.0, after=0.0, h_frac=0.5))
    res = tune(spec, client)
    assert [t["state"] for t in res["trials"]] == ["pruned"] * 3 and res["front"] == []
    assert all(any(r["t_stop"] == 2.0 and "pruned at t = 2.000 s" in r["message"] for r in t["runs"])
               for t in res["trials"])


def test_sweep_on_an_existing_scheduler(tmp_path):
    """The README's two commands (`dask scheduler`, `dask worker tcp://...`) and `--scheduler`."""
    from support.procs import free_port
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    logs = [open(tmp_path / n, "w") for n in ("scheduler.log", "worker.log")]
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=logs[0], stderr=logs[0])]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", addr, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                      stdout=logs[1], stderr=logs[1]))
        from distributed import Client
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(1, timeout=60)
        out = tmp_path / "s.json"
        r = _snakevhc("sweep", "paper-circle", "--grid", "gains.K_tran=0.5,1.0", "--seeds", "2",
                      "--set", "noise.sigma_theta=0.07", "--duration", "2", "--scheduler", addr, "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert f"on 1 Dask workers at {addr}" in r.stdout
        runs = json.loads(out.read_text())["runs"]
        tasks = make_tasks("paper-circle", [("gains.K_tran=0.5",), ("gains.K_tran=1.0",)], seeds=(0, 1),
                           fixed=NOISY, duration=2.0)
        ser = run_serial(tasks)
        assert [r["command"] for r in runs] == [t.command() for t in tasks]
        assert all(a[k] == b[k] for a, b in zip(runs, ser) for k in ("P1", "P3", "P4", "rms_dist"))
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for f in logs:
            f.close()

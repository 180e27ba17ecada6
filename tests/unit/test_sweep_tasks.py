"""Sweep tasks: exact replay, chunked runs equal whole runs, the hopeless-|h| rule, aggregation, Pareto front."""
import math

from snakevhc.app.runtime.simulation import simulate
from snakevhc.app.scenario import load_scenario
from snakevhc.app.sweep.grid import grid_points, parse_grid
from snakevhc.app.sweep.table import aggregate, task_rows, text_table
from snakevhc.app.sweep.tasks import METRICS, PruneRule, make_tasks, run_task, run_task_chunked
from snakevhc.app.sweep.tune import pareto_front

NOISY = ("noise.sigma_theta=0.07",)


def test_task_is_the_run_command():
    """A task's scenario is the one ``snakevhc run`` builds from the printed --set list."""
    t = make_tasks("paper-circle", [("gains.K_tran=0.9",)], [("model.friction_scale=0.9",)], (3,), NOISY, 4.0)[0]
    assert t.command() == ("snakevhc run paper-circle --set noise.sigma_theta=0.07 --set duration=4.0 "
                           "--set window_start=2.0 --set model.friction_scale=0.9 --set gains.K_tran=0.9 --set seed=3")
    sc = t.scenario()
    assert sc == load_scenario("paper-circle", list(t.overrides))
    assert sc.vhc.gains.K_tran == 0.9 and sc.seed == 3 and sc.duration == 4.0
    row = run_task(t)
    res = simulate(load_scenario("paper-circle", list(t.overrides)))
    assert all(row[k] == getattr(res.metrics, k) for k in METRICS)


def test_chunked_equals_whole_and_prunes_hopeless_runs():
    t = make_tasks("paper-circle", [()], seeds=(1,), fixed=NOISY, duration=4.0)[0]
    whole = run_task(t)
    chunked = run_task_chunked(t, PruneRule(chunk_s=0.7, after=math.inf))
    assert not chunked["pruned"] and all(whole[k] == chunked[k] for k in METRICS)
    assert [round(tt, 6) for tt, _ in chunked["h_trace"]][:2] == [0.7, 1.4]
    # from p(0) = (-4, 1) the snake is still far from the circle after 2 s: hopeless by a strict rule
    pr = run_task_chunked(t, PruneRule(chunk_s=1.0, after=0.0, h_frac=0.5))
    assert pr["pruned"] and pr["status"] == "pruned" and pr["t_stop"] == 2.0 and "|h| =" in pr["message"]
    assert math.isnan(pr["P1"]) and len(pr["h_trace"]) == 2


def test_diverged_point_is_reported_not_fatal():
    axes = [parse_grid("gains.K_P=10,1e5")]
    tasks = make_tasks("paper-circle", grid_points(axes), seeds=(0, 1), duration=1.0)
    rows = [run_task(t) for t in tasks]
    runs = task_rows(tasks, rows, ["gains.K_P"], [()])
    pts = aggregate(runs, ["gains.K_P"])
    assert [p["diverged"] for p in pts] == [0, 2]
    assert math.isfinite(pts[0]["P1_mean"]) and math.isnan(pts[1]["P1_mean"])
    bad = [r for r in runs if r["status"] == "diverged"]
    assert len(bad) == 2 and all(0 < r["t_stop"] < 1.0 and ("ran away" in r["message"] or "non-finite" in r["message"])
                                 for r in bad)
    assert "diverged at t =" in pts[1]["status"]
    assert pts[0]["P1_worst"] == max(r["P1"] for r in runs[:2])
    assert "diverged" in text_table(pts, ["gains.K_P"])


def test_pareto_front():
    rs = [{"trial": i, "state": "ok", "feasible": f, "a": a, "b": b}
          for i, (a, b, f) in enumerate([(1, 5, True), (2, 2, True), (3, 1, True), (3, 3, True), (0, 0, False)])]
    assert [r["trial"] for r in pareto_front(rs, ["a", "b"])] == [0, 1, 2]

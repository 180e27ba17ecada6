"""``snakevhc sweep`` (grids of overrides) and ``snakevhc tune`` (Optuna), both run on Dask."""
from __future__ import annotations

import json
import math
import sys
import time

from snakevhc.app.cli import validate as v
from snakevhc.app.cli.run import ProgressBar
from snakevhc.app.scenario import ScenarioError
from snakevhc.app.sweep.grid import SweepError, grid_points, parse_grid, parse_perturb, parse_range
from snakevhc.app.sweep.tasks import METRICS, PruneRule, make_tasks

EXIT_USAGE = 2


def _common(p) -> None:
    from snakevhc.app.cli.main import add_scenario_args
    add_scenario_args(p)
    p.add_argument("--seeds", type=int, default=1, metavar="S", help="seeds 0..S-1 per point (default 1)")
    p.add_argument("--perturb", action="append", default=[], metavar="KEY=VALUE[&KEY=VALUE]",
                   help="a perturbation case, e.g. model.friction_scale=0.9 (repeatable; 'nominal' = none); "
                        "every point runs on every case")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="robot seconds per run (the metric window becomes its second half)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786", type=v.scheduler_address,
                   help="attach to a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: worker processes (default: one per core)")


def add_parser(sub) -> None:
    """Register ``sweep`` and ``tune``."""
    sw = sub.add_parser("sweep", help="run a grid of gains (x seeds x perturbations) on Dask; table, heat map")
    _common(sw)
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=LO:HI:N|KEY=a,b,c", required=True,
                    help="a swept key, e.g. gains.K_tran=0.2:1.2:6 (repeatable)")
    sw.add_argument("--out", metavar="FILE.csv|FILE.json", type=v.output_file(".csv", ".json"),
                    help="write the table")
    sw.add_argument("--heatmap", metavar="FILE.png", type=v.output_file(".png"),
                    help="heat map of --metric over the first two --grid keys")
    sw.add_argument("--metric", default="P1", choices=METRICS, help="heat map metric (default P1)")
    sw.add_argument("--stat", default="mean", choices=("mean", "worst"), help="over seeds/perturbations")
    sw.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    sw.add_argument("--json", action="store_true", help="print the table as JSON")
    sw.set_defaults(func=cmd_sweep)

    tu = sub.add_parser("tune", help="robust multi-objective tuning with Optuna on Dask; Pareto front")
    _common(tu)
    tu.add_argument("--vary", action="append", default=[], metavar="KEY=LO:HI[:log]", required=True,
                    help="a tuned key and its range, e.g. gains.K_z=10:100 (repeatable)")
    tu.add_argument("--objective", default="rms_dist,P4", metavar="M1,M2",
                    help=f"metrics to minimise (robust means), from {', '.join(METRICS)} (default rms_dist,P4)")
    tu.add_argument("--constraint", action="append", default=[], metavar="METRIC<=VALUE",
                    help="a bound on a metric's robust mean, e.g. P3<=7 (repeatable)")
    tu.add_argument("--trials", type=int, default=50, help="trials (default 50)")
    tu.add_argument("--sampler-seed", type=int, default=0, help="Optuna sampler seed (default 0)")
    tu.add_argument("--prune-after", type=float, default=0.5, metavar="F",
                    help="prune runs whose |h| after this fraction of the run is still above max(|h| after "
                         "the first 5 s, --prune-h) (default 0.5; 'inf' disables)")
    tu.add_argument("--prune-h", type=float, default=0.5, metavar="H", help="the |h| floor of the rule (default 0.5)")
    tu.add_argument("--out", metavar="FILE.json", type=v.output_file(".json"),
                    help="write every trial and the front")
    tu.add_argument("--plot", metavar="FILE.png", type=v.output_file(".png"),
                    help="plot the trials and the Pareto front")
    tu.add_argument("--json", action="store_true", help="print the result as JSON")
    tu.set_defaults(func=cmd_tune)


def _fail(msg: str) -> int:
    print(f"snakevhc: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _check_tasks(tasks, flags) -> None:
    """Validate every task's scenario here (milliseconds each), naming the argument at fault."""
    seen = set()
    for t in tasks:
        if t.overrides in seen:
            continue
        seen.add(t.overrides)
        try:
            t.scenario()
        except (ScenarioError, ValueError) as exc:  # from_dict lets some range checks out as ValueError
            where = next((f for key, f in flags if any(o.startswith(key + "=") for o in t.overrides)
                          and key in str(exc)), None)
            raise SweepError(f"{where}: {exc}" if where else str(exc)) from None


def _setup(args):
    if args.seeds < 1:
        raise SweepError(f"--seeds {args.seeds}: must be at least 1")
    perturbs = [parse_perturb(p) for p in args.perturb] or [()]
    return perturbs, tuple(range(args.seeds))


def cmd_sweep(args) -> int:
    """``snakevhc sweep SCENARIO --grid ...``."""
    from snakevhc.app.sweep.table import aggregate, clean, task_rows, text_table, write
    try:
        axes = [parse_grid(g) for g in args.grid]
        perturbs, seeds = _setup(args)
        if args.heatmap and len(axes) < 2:
            raise SweepError(f"--heatmap {args.heatmap}: needs two --grid keys")
        if args.out and not args.out.endswith((".csv", ".json")):
            raise SweepError(f"--out {args.out}: must end in .csv or .json")
        points = grid_points(axes)
        tasks = make_tasks(args.scenario, points, perturbs, seeds, tuple(args.overrides), args.duration)
        flags = [(a.key, f"--grid {g}") for a, g in zip(axes, args.grid)]
        flags += [(o.split("=", 1)[0], f"--perturb {p}") for p, pb in zip(args.perturb, perturbs) for o in pb]
        _check_tasks(tasks, flags)
    except SweepError as exc:
        return _fail(str(exc))
    keys = [a.key for a in axes]
    bar = ProgressBar(f"sweep {len(tasks)} runs")
    done = [0]

    def on_result(i, row):
        done[0] += 1
        bar(done[0] / len(tasks))

    t0 = time.perf_counter()
    compile_s = {}
    if args.serial:
        from snakevhc.app.sweep.engine import run_serial
        rows = run_serial(tasks, on_result)
        where = "serial"
    else:
        from snakevhc.app.sweep.engine import dask_client, run_distributed, warm_workers
        with dask_client(args.scheduler, args.workers) as client:
            compile_s = warm_workers(client)
            rows = run_distributed(client, tasks, on_result)
            where = f"{len(compile_s)} Dask workers" + (f" at {args.scheduler}" if args.scheduler else " (local)")
    bar.close()
    wall = time.perf_counter() - t0
    runs = task_rows(tasks, rows, keys, perturbs)
    pts = aggregate(runs, keys)
    meta = {"scenario": args.scenario, "grid": args.grid, "seeds": args.seeds, "perturb": args.perturb,
            "set": args.overrides, "duration": args.duration, "wall_s": wall, "engine": where,
            "warm_up_s": compile_s}
    if args.out:
        write(args.out, runs, pts, meta)
    if args.heatmap:
        from snakevhc.app.sweep.heatmap import save_heatmap
        save_heatmap(args.heatmap, pts, keys[0], keys[1], f"{args.metric}_{args.stat}")
    if args.json:
        print(json.dumps({"meta": meta, "points": [{k: clean(v) for k, v in p.items()} for p in pts],
                          "runs": [{k: clean(v) for k, v in r.items()} for r in runs]}))
    else:
        print(text_table(pts, keys, args.stat))
        n_div = sum(r["status"] != "ok" for r in runs)
        print(f"{len(tasks)} runs ({len(pts)} points x {len(perturbs)} perturbations x {len(seeds)} seeds), "
              f"{n_div} diverged, {wall:.1f} s wall on {where}")
    return 0


def _fmt(v):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.5g}"


def cmd_tune(args) -> int:
    """``snakevhc tune SCENARIO --vary ... --objective ...``."""
    from snakevhc.app.sweep.table import clean_tree
    from snakevhc.app.sweep.tune import TuneSpec, evaluate, parse_constraint, parse_objectives, tune
    try:
        ranges = [parse_range(v) for v in args.vary]
        if len({r.key for r in ranges}) != len(ranges):
            raise SweepError("--vary: a key is given twice")
        objectives = parse_objectives(args.objective)
        constraints = [parse_constraint(c) for c in args.constraint]
        perturbs, seeds = _setup(args)
        if args.trials < 1:
            raise SweepError(f"--trials {args.trials}: must be at least 1")
        spec = TuneSpec(args.scenario, ranges, objectives, constraints, seeds, tuple(perturbs),
                        tuple(args.overrides), args.duration, args.trials,
                        PruneRule(after=args.prune_after, h_min=args.prune_h), args.sampler_seed)
        corners = [spec.tasks({r.key: getattr(r, end) for r in ranges}) for end in ("lo", "hi")]
        flags = [(r.key, f"--vary {v}") for r, v in zip(ranges, args.vary)]
        flags += [(o.split("=", 1)[0], f"--perturb {p}") for p, pb in zip(args.perturb, perturbs) for o in pb]
        _check_tasks(corners[0] + corners[1], flags)
    except SweepError as exc:
        return _fail(str(exc))
    from snakevhc.app.sweep.engine import dask_client, warm_workers
    bar = ProgressBar(f"tune {args.trials} trials")
    n = [0]

    def on_trial(rec):
        n[0] += 1
        bar(n[0] / args.trials)

    t0 = time.perf_counter()
    with dask_client(args.scheduler, args.workers) as client:
        warm = warm_workers(client)
        baseline = evaluate(spec, client, {})
        res = tune(spec, client, on_trial)
    bar.close()
    res.update(baseline=baseline, wall_s=time.perf_counter() - t0, warm_up_s=warm,
               objectives=objectives, constraints=args.constraint, scenario=args.scenario)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(clean_tree(res), f, indent=1)
    if args.plot:
        from snakevhc.app.sweep.heatmap import save_pareto
        save_pareto(args.plot, res["trials"], res["front"], objectives)
    if args.json:
        print(json.dumps(clean_tree(res)))
        return 0
    keys = [r.key for r in ranges]
    states = [t["state"] for t in res["trials"]]
    print("baseline (the scenario's own values): " + ", ".join(f"{o} = {_fmt(baseline[o])}" for o in objectives)
          + f" ({baseline['state']})")
    cols = ["trial"] + keys + objectives + [o + "_worst" for o in objectives]
    print("Pareto front (robust means over " f"{len(seeds)} seeds x {len(perturbs)} perturbations):")
    print("  ".join(f"{c:>12s}" for c in cols))
    if not res["front"]:
        print("  (no complete trial meets the constraints)")
    for r in res["front"]:
        print("  ".join(f"{(str(r[c]) if c == 'trial' else _fmt(r[c])):>12s}" for c in cols))
    for r in res["front"]:
        print(f"trial {r['trial']} replay:")
        for run in r["runs"]:
            print(f"  {run['command']}    # " + ", ".join(f"{o} = {run[o]!r}" for o in objectives))
    infeasible = sum(t["state"] == "ok" and not t["feasible"] for t in res["trials"])
    print(f"{len(states)} trials: {states.count('ok')} complete ({infeasible} outside the constraints), "
          f"{states.count('pruned')} pruned (hopeless |h|), {states.count('diverged')} diverged; "
          f"{res['wall_s']:.1f} s wall on {len(warm)} Dask workers")
    return 0

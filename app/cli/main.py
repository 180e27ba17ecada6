"""The snakevhc command line."""
from __future__ import annotations

import argparse
import importlib
import json
import sys

# Subcommands that live in their own modules; each module has add_parser(subparsers).
PLUGIN_COMMANDS = {
    "plant": "snakevhc.app.cli.nodes",
    "controller": "snakevhc.app.cli.nodes",
    "router": "snakevhc.app.cli.nodes",
    "serve": "snakevhc.app.cli.serve",
    "record": "snakevhc.app.cli.record",
    "resim": "snakevhc.app.cli.record",
    "replay": "snakevhc.app.cli.record",
}
# `snakevhc bench TARGET`: target -> module with bench_main(args) -> dict
BENCH_TARGETS = {
    "core": "snakevhc.app.bench.core",
    "zenoh": "snakevhc.app.bench.zenoh_link",
    "dashboard": "snakevhc.app.bench.dashboard",
    "paths": "snakevhc.app.bench.paths",
    "record": "snakevhc.app.bench.record",
}


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """The positional SCENARIO and repeatable --set KEY=VALUE of every command that runs one."""
    p.add_argument("scenario", help="built-in name (paper-circle, paper-line, paper-line-pd, ...) or a .toml file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. --set noise.sigma_theta=0.07 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    ap = argparse.ArgumentParser(prog="snakevhc", description=(
        "Simulate, tune and drive planar snake robots with the VHC maneuvering controller "
        "(Mohammadi, Rezapour, Maggiore, Pettersen). With no command: serve the dashboard."))
    sub = ap.add_subparsers(dest="command")

    run = sub.add_parser("run", help="run a scenario headless and print P1-P4")
    add_scenario_args(run)
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.add_argument("--out", metavar="FILE", help="write the per-period records to FILE.npz or FILE.csv")
    run.add_argument("--every", type=int, default=10, metavar="K",
                     help="with --out: keep every K-th period (default 10; 1 keeps all)")

    rep = sub.add_parser("reproduce", help="reproduce the paper's Table III or IV")
    rep.add_argument("table", choices=["table3", "table4"])
    rep.add_argument("--seeds", type=int, default=10, help="seeds for the noisy tests (default 10)")
    rep.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    rep.add_argument("--duration", type=float, default=None, help="override the 600 s run length")
    rep.add_argument("--json", action="store_true")

    bench = sub.add_parser("bench", help="benchmarks: core (default), paths, zenoh, dashboard")
    bench.add_argument("target", nargs="?", default="core", choices=sorted(BENCH_TARGETS))
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions (for smoke tests)")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    seen = set()
    for name, mod in PLUGIN_COMMANDS.items():
        if mod in seen:
            continue
        seen.add(mod)
        m = importlib.import_module(mod)  # a broken plugin is an error, not a missing command
        m.add_parser(sub)
    return ap


def main(argv=None) -> int:
    """Entry point of the ``snakevhc`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser()
    if not argv:
        argv = ["serve"] if _has_command(ap, "serve") else ["--help"]
    args = ap.parse_args(argv)
    from snakevhc.app.scenario import ScenarioError
    try:
        if args.command == "run":
            from snakevhc.app.cli.run import cmd_run
            return cmd_run(args)
        if args.command == "reproduce":
            from snakevhc.app.cli.run import cmd_reproduce
            return cmd_reproduce(args)
        if args.command == "bench":
            mod = importlib.import_module(BENCH_TARGETS[args.target])
            res = mod.bench_main(args)
            if args.json:
                print(json.dumps(res))
            return 0
        if args.command == "scenarios":
            from snakevhc.app.scenario import builtin_names, load_scenario
            for n in builtin_names():
                print(f"{n:24s} {load_scenario(n).description}")
            return 0
        if hasattr(args, "func"):
            return int(args.func(args) or 0)
        ap.print_help()
        return 2
    except ScenarioError as exc:
        print(f"snakevhc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _has_command(ap, name):
    for a in ap._actions:
        if isinstance(a, argparse._SubParsersAction):
            return name in a.choices
    return False


if __name__ == "__main__":
    sys.exit(main())

"""Command lines of the separate plant and controller Zenoh nodes for --sim-mode nodes-*."""
from __future__ import annotations


def node_commands(args, endpoint, overrides):
    """[plant argv, controller argv] for ``python -m``: the plant listens on endpoint, the controller connects."""
    common = ["--robot", args.robot, "--scenario", args.scenario, *overrides]
    timing = ["--lockstep"] if args.sim_mode == "nodes-lockstep" else []
    return [
        ["snakevhc.app.cli", "plant", *common, *timing, "--listen", endpoint],
        ["snakevhc.app.cli", "controller", *common, "--connect", endpoint],
    ]

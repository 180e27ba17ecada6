"""Command lines of the separate plant and controller Zenoh nodes for --sim-mode nodes-*."""
from __future__ import annotations


def node_commands(args, endpoint, overrides):
    """[plant argv, controller argv] for ``python -m``: the plant listens on endpoint, the controller connects.

    These are the very ``snakevhc plant`` / ``snakevhc controller`` processes a remote robot
    would use; they run at real time (or lockstep, as fast as the two processes can go), so
    the dashboard's time scale does not apply to them.
    """
    common = [args.scenario, "--robot", args.robot, *overrides]
    timing = ["--lockstep"] if args.sim_mode == "nodes-lockstep" else ["--realtime"]
    return [
        ["snakevhc.app.cli", "plant", *common, *timing, "--listen", endpoint],
        ["snakevhc.app.cli", "controller", *common, "--connect", endpoint],
    ]

"""`snakevhc serve` (and bare `snakevhc`): the simulated robot, its controller and the dashboard."""
from __future__ import annotations

import ipaddress
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import webbrowser

MODES = ("local", "nodes-lockstep", "nodes-realtime")


def add_parser(subparsers) -> None:
    """Add ``serve`` to the snakevhc command line."""
    from snakevhc.app.link.zenoh.session import add_session_args
    p = subparsers.add_parser("serve", help="the browser dashboard with a live simulated robot (the default command)",
                              description="Start a simulated robot and its controller, and the dashboard at "
                                          "http://127.0.0.1:8080. With --connect, attach to a robot elsewhere instead.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the web page listens on (default 127.0.0.1; anything else exposes it, with a warning)")
    p.add_argument("--port", type=int, default=8080, help="web port (default 8080; the next free one if busy)")
    p.add_argument("--robot", default="sim", help="robot id: Zenoh keys snakevhc/<robot>/... (default sim)")
    p.add_argument("--scenario", default="paper-circle", help="scenario to start with (built-in name or .toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field (repeatable)")
    p.add_argument("--sim-mode", dest="sim_mode", choices=MODES, default="local",
                   help="local: plant and controller in one loop process (any time scale); nodes-lockstep / "
                        "nodes-realtime: separate Zenoh plant and controller nodes")
    p.add_argument("--scale", type=float, default=1.0, help="initial time scale (0: as fast as possible)")
    p.add_argument("--publish-hz", type=float, default=60.0, help="state/telemetry rate of the local loop (default 60)")
    p.add_argument("--no-sim", action="store_true",
                   help="start no robot: only observe (implied by --connect)")
    p.add_argument("--loop-listen", metavar="ENDPOINT", default=None,
                   help="where the local robot listens for Zenoh (default a free tcp/127.0.0.1 port); "
                        "other observers and scripts can connect there")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    add_session_args(p, role="client")
    p.set_defaults(func=serve)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _spawn(argv):
    env = dict(os.environ)
    return subprocess.Popen([sys.executable, "-m", *argv], env=env, start_new_session=True)


def start_loop(args, endpoint):
    """Child processes that simulate the robot and run its controller, listening on endpoint."""
    ov = sum((["--set", o] for o in args.overrides), [])
    if args.sim_mode == "local":
        return [_spawn(["snakevhc.app.link.zenoh.local", "--robot", args.robot, "--scenario", args.scenario, *ov,
                        "--scale", str(args.scale), "--publish-hz", str(args.publish_hz), "--listen", endpoint])]
    return [_spawn(cmd) for cmd in node_commands(args, endpoint, ov)]


def stop_children(procs, timeout=5.0):
    """SIGTERM each child we started, then SIGKILL what is left."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    t_end = time.time() + timeout
    for p in procs:
        try:
            p.wait(max(0.05, t_end - time.time()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(2)


def serve(args) -> int:
    """Run until Ctrl-C or SIGTERM; returns an exit code."""
    import viser

    from snakevhc.app.link.zenoh.local import scale_value
    from snakevhc.app.dashboard.observer import Observer
    from snakevhc.app.dashboard.ui import Dashboard
    from snakevhc.app.scenario import ScenarioError, load_scenario
    from snakevhc.app.link.wire import WireError, keys
    from snakevhc.app.link.zenoh.session import SessionError, open_session, session_config_from_args

    try:
        keys(args.robot)
        sc = load_scenario(args.scenario, args.overrides)
        scale_value(args.scale)
    except (ScenarioError, WireError, ValueError) as exc:
        print(f"snakevhc serve: error: {exc}", file=sys.stderr)
        return 2
    if not _is_loopback(args.host):
        print(f"snakevhc serve: WARNING: the dashboard listens on {args.host}: anyone who can reach this address "
              "can steer the robot. There is no authentication.", file=sys.stderr)
    observe_only = args.no_sim or bool(args.connect) or bool(args.zenoh_config)
    procs = []
    try:
        if observe_only:
            conf = session_config_from_args(args)
        else:
            endpoint = args.loop_listen or f"tcp/127.0.0.1:{_free_port()}"
            procs = start_loop(args, endpoint)
            conf = dict(mode="peer", listen=[], connect=[endpoint])
        session = open_session(**conf)
    except (SessionError, OSError) as exc:
        stop_children(procs)
        print(f"snakevhc serve: error: {exc}", file=sys.stderr)
        return 2
    obs = Observer(session, args.robot)
    server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
    dash = None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        dash = Dashboard(server, obs, sc, defaults=load_scenario("paper-circle"),
                         can_scale=args.sim_mode == "local" and not observe_only)
        from snakevhc.app.dashboard.ui import SCALES
        dash.scale.value = next((k for k, v in SCALES.items() if v == args.scale), "1×")
        url = f"http://{args.host if args.host not in ('0.0.0.0', '::') else '127.0.0.1'}:{server.get_port()}"
        print(f"snakevhc dashboard: {url}  (robot '{args.robot}', "
              f"{'observing' if observe_only else args.sim_mode + ' simulation on ' + conf['connect'][0]}; Ctrl-C to stop)", flush=True)
        dash.start()
        threading.Thread(target=_first_sync, args=(dash, stop), daemon=True).start()
        if not args.no_browser:
            threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
        while not stop.is_set():
            for p in procs:
                if p.poll() is not None:
                    print(f"snakevhc serve: the loop process exited with status {p.returncode}", file=sys.stderr)
                    procs.remove(p)
                    break
            stop.wait(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        if dash is not None:
            dash.stop()
        server.stop()
        obs.close()
        stop_children(procs)
        try:
            session.close()
        except Exception:  # noqa: BLE001
            pass
    return 0


def _first_sync(dash, stop):
    """Read the loop's scenario as soon as its params service answers."""
    t_end = time.time() + 60.0
    while not stop.is_set() and time.time() < t_end:
        r = dash.obs.get_params(timeout=1.0)
        if r.get("ok") and dash.obs.scenario is not None:
            dash._show_scenario(dash.obs.scenario)
            dash.n_links.value = dash.obs.scenario.robot.N
            dash.ctrl.value = dash.obs.scenario.controller
            return
        time.sleep(0.3)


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

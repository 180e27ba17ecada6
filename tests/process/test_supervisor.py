"""`snakevhc serve` never leaves orphans: its children die with it however it ends."""
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest
from support.procs import free_port

WITHIN_S = 5.0  # the contract: no child survives its parent by more than this


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _group(pgid: int) -> list[int]:
    out = []
    for p in psutil.process_iter(["pid"]):
        try:
            if os.getpgid(p.pid) == pgid and _alive(p.pid):
                out.append(p.pid)
        except (ProcessLookupError, psutil.NoSuchProcess):
            pass
    return out


def _start_serve(*extra):
    """`snakevhc --no-browser --port P` (bare, no `serve`) in a session of its own; returns (proc, children)."""
    p = subprocess.Popen([sys.executable, "-m", "snakevhc.app.cli", "--no-browser", "--port", str(free_port()), *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in p.stdout], daemon=True).start()
    t_end = time.monotonic() + 120
    seen, url = [], False
    while time.monotonic() < t_end and p.poll() is None:
        try:
            ln = lines.get(timeout=0.5)
            seen.append(ln)
            url = url or "snakevhc dashboard: http://" in ln
        except queue.Empty:
            pass
        kids = psutil.Process(p.pid).children(recursive=True) if p.poll() is None else []
        if url and kids:
            return p, [k.pid for k in kids]
    p.kill()
    pytest.fail(f"serve did not start (rc {p.poll()}):\n{''.join(seen)}")


def _assert_all_gone(p, children):
    """No child and no other process of serve's group is alive WITHIN_S after the signal."""
    t_end = time.monotonic() + WITHIN_S
    while time.monotonic() < t_end:
        left = [c for c in children if _alive(c)] + [g for g in _group(p.pid) if g != p.pid]
        if not left:
            return
        time.sleep(0.1)
    survivors = sorted(set(c for c in children if _alive(c)) | set(_group(p.pid)) - {p.pid})
    for pid in survivors:  # clean up before failing
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.kill()
    pytest.fail(f"still alive {WITHIN_S} s after the signal: {survivors}, serve rc {p.poll()}")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP, signal.SIGTERM])
def test_serve_children_die_with_it(sig):
    p, children = _start_serve()
    assert all(os.getpgid(c) == p.pid for c in children), "children must stay in serve's process group"
    os.kill(p.pid, sig)
    _assert_all_gone(p, children)
    assert p.wait(30) == (-signal.SIGKILL if sig == signal.SIGKILL else 0)  # else a clean shutdown, not a crash


def test_nodes_mode_children_die_with_a_killed_serve():
    p, children = _start_serve("--sim-mode", "nodes-realtime")
    t_end = time.monotonic() + 60  # plant and controller are started together; wait for both
    while time.monotonic() < t_end and len(children) < 2:
        children = [k.pid for k in psutil.Process(p.pid).children(recursive=True)]
        time.sleep(0.2)
    os.kill(p.pid, signal.SIGKILL)
    _assert_all_gone(p, children)


def test_bad_port_exits_2_with_one_line():
    r = subprocess.run([sys.executable, "-m", "snakevhc.app.cli", "serve", "--port", "99999", "--no-browser"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--port" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.slow
def test_cold_start_says_it_compiles_then_the_simulation_runs(tmp_path):
    """An empty kernel cache: serve says so before its URL, compiles in a child, then starts the loop."""
    from snakevhc.app.link.zenoh.session import open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    p = subprocess.Popen([sys.executable, "-m", "snakevhc.app.cli", "--no-browser", "--port", str(free_port()),
                          "--loop-listen", endpoint], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=env, start_new_session=True)
    lines = []
    threading.Thread(target=lambda: [lines.append(ln) for ln in p.stdout], daemon=True).start()
    got = threading.Event()
    s = open_session(mode="peer", listen=[], connect=[endpoint])
    sub = s.declare_subscriber("snakevhc/sim/state", lambda _: got.set())
    try:
        assert got.wait(600), "no state from the loop after the compile:\n" + "".join(lines)
        text = "".join(lines)
        i_compile = text.find("compiling kernels, first run only")
        i_url = text.find("snakevhc dashboard: http://")
        assert 0 <= i_compile < i_url, text  # said before anything else happened
        assert "kernels ready" in text  # the warm-up child reported its progress
    finally:
        sub.undeclare()
        s.close()
        os.kill(p.pid, signal.SIGTERM)
        p.wait(20)


def test_a_failed_start_is_reported_and_the_children_already_started_are_stopped(tmp_path):
    from snakevhc.app.cli.supervisor import Supervisor, SupervisorError

    (tmp_path / "sleeper.py").write_text("import time\ntime.sleep(120)\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    sup = Supervisor(grace_s=2.0)
    first = sup.start("sleeper", "sleeper", env=env)
    assert first.poll() is None and os.getpgid(first.pid) == os.getpgid(0)  # in our process group
    with pytest.raises(SupervisorError, match="cannot start the second process"):
        sup.start("second", "sleeper", env=env, cwd=str(tmp_path / "no-such-folder"))
    assert first.wait(5) is not None and not sup.children
    crashed = sup.start("crashed", "no_such_module_here", env=env, stderr=subprocess.DEVNULL)
    crashed.wait(30)
    assert sup.exited() == [("crashed", 1)]  # an early exit is reported with its status
    sup.stop()

"""The children a ``snakevhc`` command starts: they die with it, and a failed start is reported.

Every child is a ``python -m ...`` process that

- stays in the parent's process group, so a signal to the group (a terminal's SIGHUP when it
  closes, Ctrl-C's SIGINT, ``kill -- -PGID``) reaches it too;
- gets a Linux parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGKILL)`` by default, set in
  the child before it runs anything), so it ends when its parent dies by any means, even
  SIGKILL; nobody is left to wait for a graceful exit then. The signal fires when the
  *thread* that started the child ends: start children from the main thread (or one that
  lives as long as the process);
- is stopped by :meth:`Supervisor.stop` (SIGTERM, then SIGKILL after a grace period), which
  the parent runs on SIGTERM, SIGHUP, Ctrl-C and normal exit.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _load_prctl():
    """libc's prctl, loaded in the parent (the forked child must not load libraries)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.prctl
        fn.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
        fn.restype = ctypes.c_int
        return fn
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()


def die_with_parent(sig: int = signal.SIGKILL):
    """A preexec_fn: the child gets ``sig`` when its parent dies (Linux); exits if it already has."""
    parent = os.getpid()

    def preexec():
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent died between fork and prctl
            os._exit(1)
    return preexec


class SupervisorError(RuntimeError):
    """A child could not be started (the ones started before it are stopped)."""


class Supervisor:
    """Start, watch and stop the child processes of one command.

    ``start(name, module, *args)`` runs ``python -m module args``; ``exited()`` returns the
    children that ended since the last call as (name, returncode); ``stop()`` ends the rest.
    """

    def __init__(self, prog: str = "snakevhc", death_signal: int = signal.SIGKILL, grace_s: float = 3.0):
        self.prog = prog
        self.death_signal = death_signal
        self.grace_s = grace_s
        self.children: dict[str, subprocess.Popen] = {}
        self._thread = threading.get_ident()

    def start(self, name: str, module: str, *args: str, env=None, **popen_kw) -> subprocess.Popen:
        """Start ``python -m module args`` as child ``name``; SupervisorError (all children stopped) if it fails."""
        if threading.get_ident() != self._thread:
            raise SupervisorError("children must be started from the thread that made the Supervisor")
        argv = [sys.executable, "-m", module, *map(str, args)]
        try:
            p = subprocess.Popen(argv, env=dict(os.environ if env is None else env),
                                 preexec_fn=die_with_parent(self.death_signal), **popen_kw)
        except (OSError, subprocess.SubprocessError) as exc:
            self.stop()
            raise SupervisorError(f"cannot start the {name} process ({' '.join(argv[2:4])}): {exc}") from None
        p.name = name
        self.children[name] = p
        return p

    def running(self) -> list[str]:
        return [n for n, p in self.children.items() if p.poll() is None]

    def exited(self) -> list[tuple[str, int]]:
        """Children that ended since the last call, as (name, returncode); they are forgotten."""
        out = [(n, p.returncode) for n, p in self.children.items() if p.poll() is not None]
        for n, _ in out:
            del self.children[n]
        return out

    def stop(self, timeout: float | None = None) -> None:
        """SIGTERM every running child, wait up to the grace period, SIGKILL what is left."""
        timeout = self.grace_s if timeout is None else timeout
        procs = list(self.children.values())
        for p in procs:
            if p.poll() is None:
                try:
                    p.terminate()
                except ProcessLookupError:
                    pass
        t_end = time.monotonic() + timeout
        for p in procs:
            try:
                p.wait(max(0.05, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(2)
        self.children.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


class Stopped(BaseException):
    """Raised in the main thread by :func:`stop_on_signals`: unwind now, run the finally blocks."""


def stop_on_signals(stop: threading.Event, signals=(signal.SIGTERM, signal.SIGHUP)) -> None:
    """SIGTERM and SIGHUP (a closed terminal) set ``stop`` and raise :class:`Stopped` in the main
    thread, so the command stops its children and exits even while it is busy starting up;
    a second signal during the cleanup only sets ``stop``."""
    def handler(*_):
        already = stop.is_set()
        stop.set()
        if not already:
            raise Stopped
    for sig in signals:
        signal.signal(sig, handler)

"""Child ``snakevhc`` processes for tests: logged spawns, sure cleanup."""
from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from snakevhc.app.cli.supervisor import free_port

__all__ = ["ProcessGroup", "exit_code", "free_port", "wait_for", "wait_line"]


def wait_for(cond, timeout: float, what: str, poll: float = 0.02) -> None:
    """Poll ``cond()`` until it is true (an IndexError, KeyError or TypeError counts as not yet);
    the test fails after ``timeout`` s, naming ``what``."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with contextlib.suppress(IndexError, KeyError, TypeError):
            if cond():
                return
        time.sleep(poll)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def exit_code(p: subprocess.Popen, timeout: float) -> int:
    """The exit status of ``p``; the test fails if it is still running after ``timeout`` s."""
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{getattr(p, 'name', p.args)} did not finish within {timeout} s")


def wait_line(p: subprocess.Popen, text: str, timeout: float) -> None:
    """Wait until the spawned process ``p`` logs ``text``; the test fails if it exits first or times out."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if text in p.logfile.read_text():
            return
        if p.poll() is not None:
            pytest.fail(f"{p.name} exited ({p.returncode}) before printing {text!r}")
        time.sleep(0.05)
    pytest.fail(f"{p.name} did not print {text!r} within {timeout} s")


class ProcessGroup:
    """``spawn(name, *cli_args)`` starts ``python -m snakevhc.app.cli ...`` in ``workdir`` with its
    output in ``workdir/<name><suffix>.log``; ``close()`` kills every process still running and
    prints the tail of each log (pytest shows it for a failing test)."""

    def __init__(self, workdir, tail: int = 3000, suffix: str = ""):
        self.workdir = Path(workdir)
        self.tail = tail
        self.suffix = suffix
        self.procs: list[subprocess.Popen] = []

    def spawn(self, name: str, *args, env=None) -> subprocess.Popen:
        logfile = self.workdir / f"{name}{self.suffix}.log"
        log = open(logfile, "w")
        p = subprocess.Popen([sys.executable, "-m", "snakevhc.app.cli", *args], stdout=log, stderr=log,
                             cwd=self.workdir, env=env)
        p.name, p.logfile = name, logfile
        self.procs.append(p)
        return p

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM every process still running (a graceful exit: records saved), wait, then close()."""
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout)
        self.close()

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(10)
        for p in self.procs:
            print(f"--- {p.name} (rc {p.returncode}) ---\n{p.logfile.read_text()[-self.tail:]}")

"""Child ``snakevhc`` processes for tests: logged spawns, sure cleanup."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from snakevhc.app.cli.supervisor import free_port

__all__ = ["ProcessGroup", "free_port"]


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

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(10)
        for p in self.procs:
            print(f"--- {p.name} (rc {p.returncode}) ---\n{p.logfile.read_text()[-self.tail:]}")

"""Start ``snakevhc serve`` as a child process and wait for its URL (benchmark and browser tests)."""
from __future__ import annotations

import re
import subprocess
import sys
import threading
import time

from snakevhc.app.cli.supervisor import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
URL_RE = re.compile(r"snakevhc dashboard: (http://\S+)")


class Served:
    """``with Served(scale=20) as srv``: a real dashboard server; srv.url, .endpoint (its loop's
    Zenoh endpoint), .port, .proc and .lines (its output so far). Stopped on exit."""

    def __init__(self, *extra, scale: float = 20, timeout: float = 60):
        self.port, zport = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{zport}"
        self.cmd = [sys.executable, "-m", "snakevhc.app.cli", "serve", "--no-browser", "--port", str(self.port),
                    "--loop-listen", self.endpoint, "--scale", str(scale), *extra]
        self.timeout = timeout
        self.lines: list[str] = []
        self.url = None
        self.proc = None

    def __enter__(self) -> Served:
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        threading.Thread(target=lambda: [self.lines.append(x) for x in self.proc.stdout], daemon=True).start()
        try:
            t_end = time.time() + self.timeout
            while self.url is None and time.time() < t_end:
                for x in list(self.lines):
                    m = URL_RE.search(x)
                    if m:
                        self.url = m.group(1)
                if self.proc.poll() is not None:
                    raise RuntimeError("snakevhc serve exited:\n" + "".join(self.lines[-40:]))
                time.sleep(0.1)
            if self.url is None:
                raise RuntimeError("snakevhc serve printed no URL:\n" + "".join(self.lines[-40:]))
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Terminate the server (kill it if it does not stop within 10 s)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __exit__(self, *exc) -> None:
        self.stop()

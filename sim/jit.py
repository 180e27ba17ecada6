"""The one decorator every compiled kernel uses: numba's njit, cached on disk.

numba validates a cached function against its own source file only, so a change in a
kernel it calls (say, a path kernel inlined into the controller) would otherwise leave a
stale compiled loop in use. Here the cache directory is keyed by a hash of every source
file of sim/, control/ and the compiled loops of app/, so any change starts a fresh
cache. ``NUMBA_CACHE_DIR`` in the environment, if set, wins.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent
_SOURCES = ("sim", "control", "app/runtime", "app/bench/core.py", "app/bench/sweep.py", "app/record/encode.py",
            "app/record/floatfmt.py")


def source_key() -> str:
    """A hash of numba's version and the compiled sources: a change gets a fresh cache directory."""
    root = _HERE.parent
    h = hashlib.sha256(numba.__version__.encode())
    for entry in _SOURCES:
        p = root / entry
        files = sorted(p.rglob("*.py")) if p.is_dir() else ([p] if p.exists() else [])
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "snakevhc"
    numba.config.CACHE_DIR = str(_base / f"numba-{source_key()}")

njit = functools.partial(numba.njit, cache=True)

"""Parse the sweep and tune axes (``KEY=LO:HI:N``, ``KEY=a,b,c``, ``KEY=LO:HI``) and perturbations."""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from snakevhc.app.scenario.schema import parse_value


class SweepError(ValueError):
    """Bad sweep input; the message names the command-line argument (``--grid KEY=...: why``)."""


@dataclass(frozen=True)
class Axis:
    """One swept scenario key and its values, in order."""

    key: str
    values: tuple


@dataclass(frozen=True)
class Range:
    """One tuned scenario key: a continuous interval, searched on a log scale if ``log``."""

    key: str
    lo: float
    hi: float
    log: bool = False


def _split_kv(flag: str, text: str):
    if "=" not in text:
        raise SweepError(f"{flag} {text}: expected KEY=VALUE")
    key, val = text.split("=", 1)
    key, val = key.strip(), val.strip()
    if not key or not val:
        raise SweepError(f"{flag} {text}: expected KEY=VALUE")
    return key, val


def _number(flag, text, what, s):
    try:
        v = float(s)
    except ValueError:
        raise SweepError(f"{flag} {text}: {what} must be a number, got {s!r}") from None
    if not math.isfinite(v):
        raise SweepError(f"{flag} {text}: {what} must be finite, got {s!r}")
    return v


def fmt_value(v) -> str:
    """A value as the text of ``--set KEY=VALUE`` that parses back to exactly the same value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    raise TypeError(f"cannot format {v!r}")


def parse_grid(text: str, flag: str = "--grid") -> Axis:
    """``KEY=LO:HI:N`` (N evenly spaced values, ends included) or ``KEY=a,b,c`` (a list)."""
    key, val = _split_kv(flag, text)
    if ":" in val:
        parts = val.split(":")
        if len(parts) != 3:
            raise SweepError(f"{flag} {text}: expected KEY=LO:HI:N or KEY=a,b,c")
        lo = _number(flag, text, "LO", parts[0])
        hi = _number(flag, text, "HI", parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise SweepError(f"{flag} {text}: N must be a whole number, got {parts[2]!r}") from None
        if n < 1 or n > 10000:
            raise SweepError(f"{flag} {text}: N must be between 1 and 10000, got {n}")
        if n == 1 and lo != hi:
            raise SweepError(f"{flag} {text}: N = 1 needs LO = HI")
        values = tuple(float(x) for x in np.linspace(lo, hi, n))
    else:
        items = [s.strip() for s in val.split(",")]
        if any(not s for s in items):
            raise SweepError(f"{flag} {text}: empty value in the list")
        values = tuple(parse_value(s) for s in items)
    if len(set(map(fmt_value, values))) != len(values):
        raise SweepError(f"{flag} {text}: repeated values")
    return Axis(key, values)


def parse_range(text: str, flag: str = "--vary") -> Range:
    """``KEY=LO:HI`` or ``KEY=LO:HI:log`` (LO < HI; log needs LO > 0)."""
    key, val = _split_kv(flag, text)
    parts = val.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise SweepError(f"{flag} {text}: expected KEY=LO:HI or KEY=LO:HI:log")
    lo = _number(flag, text, "LO", parts[0])
    hi = _number(flag, text, "HI", parts[1])
    if not lo < hi:
        raise SweepError(f"{flag} {text}: LO must be below HI")
    log = len(parts) == 3
    if log and lo <= 0:
        raise SweepError(f"{flag} {text}: a log range needs LO > 0")
    return Range(key, lo, hi, log)


def parse_perturb(text: str, flag: str = "--perturb") -> tuple:
    """One perturbation case: ``KEY=VALUE`` or several joined by ``&`` (applied together); ``nominal`` = none."""
    if text.strip() == "nominal":
        return ()
    out = []
    for part in text.split("&"):
        key, val = _split_kv(flag, part)
        out.append(f"{key}={fmt_value(parse_value(val))}")
    return tuple(out)


def grid_points(axes) -> list[tuple]:
    """Every combination of the axes' values, the last axis fastest, as ``("KEY=VALUE", ...)``."""
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise SweepError(f"--grid: key given twice: {', '.join(sorted({k for k in keys if keys.count(k) > 1}))}")
    return [tuple(f"{k}={fmt_value(v)}" for k, v in zip(keys, combo))
            for combo in itertools.product(*[a.values for a in axes])]


__all__ = ["Axis", "Range", "SweepError", "fmt_value", "grid_points", "parse_grid", "parse_perturb", "parse_range"]

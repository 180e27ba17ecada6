"""The one number parser and formatter of every field on the page.

A field accepts exactly what Python's ``float()`` accepts (``1e-3``, ``2.5E1``, `` 12 ``),
and refuses the rest with a message naming the field: a decimal comma (``1,5``), letters,
an empty box, and NaN or infinity unless the field allows them.
"""
from __future__ import annotations

import math
import re


class NumberError(ValueError):
    """A field's text is not a number it accepts (the message names the field)."""


def parse_number(text, label: str = "value", allow_inf: bool = False, integer: bool = False) -> float:
    """The float that text denotes, or NumberError with a message a user can act on."""
    s = "" if text is None else str(text).strip()
    if not s:
        raise NumberError(f"{label}: empty — type a number (e.g. 0.5 or 1e-3)")
    if "," in s:
        raise NumberError(f"{label}: '{s}' is not a number — use a decimal point, not a comma")
    try:
        v = float(s)
    except ValueError:
        raise NumberError(f"{label}: '{s}' is not a number (e.g. 0.5, 12 or 2.5e1)") from None
    if math.isnan(v):
        raise NumberError(f"{label}: NaN is not allowed")
    if math.isinf(v) and not allow_inf:
        raise NumberError(f"{label}: infinity is not allowed here")
    if integer:
        if not v.is_integer():
            raise NumberError(f"{label}: '{s}' is not a whole number")
        return float(int(v))
    return v


def format_number(v: float) -> str:
    """Short text that parses back to v exactly (repr for odd values, no trailing noise)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    v = float(v)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    for digits in range(6, 18):
        s = f"{v:.{digits}g}"
        if float(s) == v:
            return s
    return repr(v)


_RANGE = re.compile(r"^(?P<key>[\w.]+) must be in (?P<lb>[(\[])(?P<lo>[-+\w.]+), (?P<hi>[-+\w.]+)(?P<rb>[)\]]), "
                    r"got (?P<v>[-+\w.]+)$")


def format_metric(v, unit: str = "") -> str:
    """A shown value: 4 significant digits and its unit, "–" when unknown (NaN, not a float), "∞"."""
    if not isinstance(v, float) or math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.4g}{unit}"


def in_display_units(message: str, key: str, scale: float, unit: str) -> str:
    """A range error about key, restated in the field's display units (e.g. degrees)."""
    m = _RANGE.match(message.strip())
    if not m or m["key"] != key or scale == 1.0:
        return message

    def conv(x):
        try:
            return format_number(round(float(x) * scale, 6)) + unit
        except ValueError:
            return x
    return (f"{key} must be in {m['lb']}{conv(m['lo'])}, {conv(m['hi'])}{m['rb']}, got {conv(m['v'])}")

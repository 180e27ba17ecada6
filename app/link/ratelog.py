"""Log lines that cannot flood: one line per reason at most every ``interval`` seconds.

The first occurrence of a reason is written at once; repeats within the interval are
counted and folded into the next line for that reason ("... (37 more in 5.0 s)");
``summary()`` lists every reason's total for the exit line. The clock is injected, so the
rules are testable without waiting.
"""
from __future__ import annotations

import time


class RateLimitedLog:
    """``note(reason, text)`` writes ``text`` through ``sink`` at most once per interval per reason."""

    def __init__(self, sink, interval: float = 5.0, clock=time.monotonic):
        self.sink = sink
        self.interval = float(interval)
        self.clock = clock
        self.total: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def note(self, reason: str, text: str) -> bool:
        """Count one occurrence; True if a line was written."""
        now = self.clock()
        self.total[reason] = self.total.get(reason, 0) + 1
        last = self._last.get(reason)
        if last is not None and now - last < self.interval:
            self._held[reason] = self._held.get(reason, 0) + 1
            return False
        held = self._held.pop(reason, 0)
        more = f" ({held} more in {now - last:.1f} s)" if held and last is not None else ""
        self._last[reason] = now
        self.sink(text + more)
        return True

    def summary(self) -> str:
        """'reason count, ...' over the whole run ('' if nothing was noted)."""
        return ", ".join(f"{r} {n}" for r, n in sorted(self.total.items()))

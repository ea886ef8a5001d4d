"""Progress of a long command on stderr: done / total, rate and the time left.

One line per report, at most every ``period_s`` (a log or a CI console keeps them all);
the first and the last are always printed.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


def _fmt_s(seconds: float) -> str:
    """``m:ss`` or ``h:mm:ss``; ``?`` for an unknown time."""
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


class Progress:
    """``label: 40/120 runs (33 %), 1:02 elapsed, 2:04 left``."""

    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "",
        *,
        period_s: float = 5.0,
        stream: TextIO | None = None,
        enabled: bool = True,
    ) -> None:
        self.label = label
        self.total = float(total)
        self.unit = unit
        self.period_s = period_s
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self._t0 = time.monotonic()
        self._last = -float("inf")
        self.done = 0.0

    def update(self, done: float, note: str = "", *, force: bool = False) -> None:
        self.done = float(done)
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < self.period_s):
            return
        self._last = now
        el = now - self._t0
        frac = self.done / self.total if self.total > 0 else 1.0
        left = el * (1.0 - frac) / frac if frac > 0 else float("inf")
        unit = f" {self.unit}" if self.unit else ""
        tail = f"; {note}" if note else ""
        print(f"{self.label}: {self.done:g}/{self.total:g}{unit} ({100 * frac:.0f} %), "
              f"{_fmt_s(el)} elapsed, {_fmt_s(left)} left{tail}", file=self.stream,
              flush=True)  # fmt: skip

    def finish(self, note: str = "") -> None:
        self.update(self.total, note, force=True)

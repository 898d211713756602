"""Rate-limited log lines of the server on stderr (one per kind per second, wall clock)."""

from __future__ import annotations

import math
import time
from typing import TextIO

LOG_INTERVAL_S = 1.0
"""Rate limit of repeated log lines and STATUSTEXTs of one kind (wall seconds)."""


class Reporter:
    """Log lines on stderr, at most one per kind per :data:`LOG_INTERVAL_S` (wall clock)."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def allow(self, kind: str) -> bool:
        now = time.monotonic()
        if now - self._last.get(kind, -math.inf) < LOG_INTERVAL_S:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return False
        self._last[kind] = now
        return True

    def log(self, kind: str, text: str, *, limited: bool = True) -> bool:
        """Print ``text`` unless a line of this ``kind`` went out less than a second ago."""
        if limited and not self.allow(kind):
            return False
        extra = self._suppressed.pop(kind, 0)
        suffix = f" ({extra} similar suppressed)" if extra else ""
        print(f"sitl: {text}{suffix}", file=self.out, flush=True)
        return True

"""Rate-limited log lines of the server on stderr (one per kind per second, wall clock)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TextIO

LOG_INTERVAL_S = 1.0
"""Rate limit of repeated log lines and STATUSTEXTs of one kind (wall seconds)."""


class Reporter:
    """Log lines on ``out``, at most one per kind per :data:`LOG_INTERVAL_S` of ``clock``
    (the wall clock's monotonic seconds unless told)."""

    def __init__(self, out: TextIO, clock: Callable[[], float] = time.monotonic) -> None:
        self.out = out
        self.clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def allow(self, kind: str) -> bool:
        """True (and the kind's interval restarts) unless a line of ``kind`` went out less
        than :data:`LOG_INTERVAL_S` ago; a refusal is counted for the next line's suffix."""
        now = self.clock()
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

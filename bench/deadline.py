"""A deadline scheduler for the bench's periodic loops (ramps, keepalive).

It waits until the next absolute deadline rather than sleeping a fixed period, so the work
of each cycle does not stretch the period, and it counts the deadlines it missed.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class DeadlineScheduler:
    """Ticks every ``period_s`` on ``clock``; :meth:`wait` returns at the next deadline."""

    def __init__(
        self,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s}")
        self.period_s = period_s
        self._clock = clock
        self._sleep = sleep
        self._next = clock() + period_s
        self.overruns = 0

    def wait(self) -> float:
        """Block until the next deadline; return the clock then. Missed deadlines are
        skipped (and counted in :attr:`overruns`) instead of being run back to back."""
        now = self._clock()
        if now > self._next + self.period_s:
            missed = int((now - self._next) / self.period_s)
            self.overruns += missed
            self._next += missed * self.period_s
        delay = self._next - now
        if delay > 0:
            self._sleep(delay)
        self._next += self.period_s
        return self._clock()

"""Pacing for the bench's periodic loops (ramps, keepalive): the blocking shell of the pure
:class:`companion.scheduler.DeadlineScheduler`.

It waits until the next absolute deadline rather than sleeping a fixed period, so the work
of each cycle does not stretch the period; deadlines missed are skipped (no catch-up burst)
and counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from companion.scheduler import DeadlineScheduler


class PacedLoop:
    """Ticks every ``period_s`` on ``clock``; :meth:`wait` returns at the next deadline."""

    def __init__(
        self,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._clock = clock
        self._sleep = sleep
        self._schedule = DeadlineScheduler(period_s, start_s=clock() + period_s)

    @property
    def period_s(self) -> float:
        """The period, s."""
        return self._schedule.period_s

    @property
    def overruns(self) -> int:
        """Deadlines skipped because a cycle ran past them."""
        return self._schedule.missed_ticks

    def wait(self) -> float:
        """Block until the next deadline; return the clock then. Missed deadlines are
        skipped (and counted in :attr:`overruns`) instead of being run back to back."""
        now = self._clock()
        delay = self._schedule.time_to_next_s(now)
        while delay > 0.0:
            self._sleep(delay)
            now = self._clock()
            delay = self._schedule.time_to_next_s(now)
        self._schedule.poll(now)
        return now

"""A pure deadline scheduler: the time is an input, so any clock can drive it.

Ticks are due at ``start_s + k * period_s``. The runtime feeds it the vehicle's clock (the
timestamps of fresh telemetry), so against a lock-step simulator the loop runs as fast as
the simulator answers, and against a real-time vehicle at the vehicle's pace. The link feeds
it the wall clock for its own heartbeats. Deadlines are computed from the tick index, never
accumulated, so they do not drift.

A tick that starts after a later deadline has already passed skips the deadlines in between
(no catch-up burst): those count as missed ticks and the tick counts as an overrun. A tick
whose work finishes after the next deadline also counts as an overrun.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from companion.errors import CompanionError

TIME_TOLERANCE_S = 1e-6
"""Slack when comparing times: telemetry stamped in whole milliseconds lands on deadlines."""


class SchedulerError(CompanionError, ValueError):
    """A scheduler was configured or fed with an impossible value."""


class Tick(NamedTuple):
    """One due tick (a named tuple: it is made every control period).

    Attributes:
        index: k of the deadline this tick serves.
        deadline_s: that deadline, on the clock the scheduler is fed.
        lateness_s: how long after the deadline the tick was noticed.
        missed: deadlines skipped since the previous tick (0 when on time).
    """

    index: int
    deadline_s: float
    lateness_s: float
    missed: int


class DeadlineScheduler:
    """Says when a periodic tick is due, given the time now; counts overruns and misses."""

    def __init__(self, period_s: float, start_s: float | None = None) -> None:
        """A scheduler with ticks every ``period_s``; the first deadline is ``start_s``
        (or the first time it is polled, when None)."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise SchedulerError(f"period_s must be finite and > 0, got {period_s}")
        if start_s is not None and not math.isfinite(start_s):
            raise SchedulerError(f"start_s must be finite, got {start_s}")
        self.period_s = float(period_s)
        self._start_s = start_s
        self._next_index = 0
        self.ticks = 0
        self.overruns = 0
        self.missed_ticks = 0
        self._last_now_s = -math.inf
        self._overrun_reported = False

    @property
    def started(self) -> bool:
        """True once the first deadline is fixed."""
        return self._start_s is not None

    @property
    def start_s(self) -> float | None:
        """The first deadline, or None before the first poll."""
        return self._start_s

    def next_deadline_s(self) -> float | None:
        """The next deadline not yet served (None before the first poll without a start)."""
        if self._start_s is None:
            return None
        return self._start_s + self._next_index * self.period_s

    def time_to_next_s(self, now_s: float) -> float:
        """Seconds from ``now_s`` to the next deadline (0 when due, or before the start)."""
        deadline = self.next_deadline_s()
        return 0.0 if deadline is None else max(0.0, deadline - now_s)

    def poll(self, now_s: float) -> Tick | None:
        """The tick due at ``now_s``, or None when the next deadline is still ahead.

        A time earlier than one already seen (a clock that jumped back) is never due.
        """
        if not math.isfinite(now_s):
            raise SchedulerError(f"now_s must be finite, got {now_s}")
        if now_s < self._last_now_s:
            return None
        self._last_now_s = now_s
        if self._start_s is None:
            self._start_s = float(now_s)
        deadline = self._start_s + self._next_index * self.period_s
        if now_s < deadline - TIME_TOLERANCE_S:
            return None
        latest = math.floor((now_s - self._start_s + TIME_TOLERANCE_S) / self.period_s)
        latest = max(latest, self._next_index)
        missed = latest - self._next_index
        if missed > 0:
            # A late finish already counted the overrun that made these deadlines pass.
            if not self._overrun_reported:
                self.overruns += 1
            self.missed_ticks += missed
        self._overrun_reported = False
        self._next_index = latest + 1
        self.ticks += 1
        served = self._start_s + latest * self.period_s
        return Tick(index=latest, deadline_s=served, lateness_s=now_s - served, missed=missed)

    def finish(self, now_s: float) -> bool:
        """Report that the current tick's work ended at ``now_s``; True (and an overrun
        counted) when it ended after the next deadline."""
        deadline = self.next_deadline_s()
        if deadline is not None and now_s > deadline + TIME_TOLERANCE_S:
            if not self._overrun_reported:
                self.overruns += 1
            self._overrun_reported = True
            return True
        return False

"""The real-time clock of the server: wall time to physics ticks, on deadlines."""

from __future__ import annotations

import math

MAX_CATCH_UP_S = 0.25
"""Real time: a lag behind the wall clock beyond this is dropped (counted), not caught up."""
MIN_WAKE_PERIOD_S = 0.001


class RealtimeClock:
    """Deadline scheduler mapping the wall clock to physics ticks (with a speed factor).

    The sim time follows ``tick0 + (now - wall0) * ticks_per_wall_s``; the loop wakes at
    deadlines every ``period_s`` (computed from the start, never accumulated). A wake-up that
    misses a whole period counts an overrun; a lag beyond :data:`MAX_CATCH_UP_S` is dropped
    (the clock re-anchors) and counted as well.
    """

    def __init__(self, ticks_per_wall_s: float, period_s: float) -> None:
        self.rate = float(ticks_per_wall_s)
        self.period_s = max(float(period_s), MIN_WAKE_PERIOD_S)
        self.max_lag_ticks = max(1, round(MAX_CATCH_UP_S * self.rate))
        self.overruns = 0
        self.resyncs = 0
        self.wall0 = 0.0
        self.tick0 = 0
        self.next_deadline = 0.0

    def start(self, now: float, tick: int) -> None:
        """Anchor the sim clock at ``tick`` to the wall time ``now``."""
        self.wall0 = now
        self.tick0 = tick
        self.next_deadline = now + self.period_s

    def tick_at(self, wall_s: float) -> int:
        """The physics tick the sim clock maps the wall time ``wall_s`` to."""
        return self.tick0 + math.floor((wall_s - self.wall0) * self.rate)

    def ticks_due(self, now: float, tick: int) -> int:
        """Physics ticks to run now (0 before the next deadline); moves the deadline on."""
        if now < self.next_deadline:
            return 0
        if now - self.next_deadline > self.period_s:
            self.overruns += 1
        target = self.tick0 + math.floor((now - self.wall0) * self.rate)
        due = target - tick
        if due > self.max_lag_ticks:
            self.resyncs += 1
            due = self.max_lag_ticks
            self.wall0 = now
            self.tick0 = tick + due
        k = math.floor((now - self.wall0) / self.period_s) + 1
        self.next_deadline = self.wall0 + k * self.period_s
        return max(0, due)

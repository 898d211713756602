"""CPU and latency figures of the control ticks (the benchmark's numbers).

A :class:`TickProfile` is told when each tick began (vehicle and wall time) and, for the
ticks that sent a control output, how long its parts took on the wall clock; it puts the
medians, the real-time span and the CPU time per tick into the flight's report.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

US_PER_S = 1e6


def _cpu_times_s() -> tuple[float, float]:
    """User and system CPU time of this process so far, s."""
    t = os.times()
    return t.user, t.system


class TickProfile:
    """What the control ticks cost (see the module docstring)."""

    def __init__(self) -> None:
        self.ticks = 0
        self.first: tuple[float, float] | None = None
        """(vehicle time, wall time) of the first tick."""
        self.last: tuple[float, float] | None = None
        self._first_cpu_s: tuple[float, float] | None = None
        self._cpu_us_per_tick: tuple[float, float] | None = None
        self._compute_us: list[float] = []
        self._controller_us: list[float] = []
        self._presend_us: list[float] = []
        self._decode_us: list[float] = []

    def tick(self, t_s: float, wall_s: float) -> None:
        """A tick on the state of vehicle time ``t_s``, noticed at ``wall_s``."""
        if self.first is None:
            self.first = (t_s, wall_s)
            self._first_cpu_s = _cpu_times_s()
        self.last = (t_s, wall_s)
        self.ticks += 1

    def sent(
        self, wall0_s: float, presend_wall_s: float, sent_wall_s: float, law_us: float,
        decode_s: float,
    ) -> None:  # fmt: skip
        """A tick that began at ``wall0_s`` sent its output: encoded at ``presend_wall_s``,
        sent at ``sent_wall_s``, the control law took ``law_us``, the datagram's decode
        ``decode_s``."""
        self._compute_us.append((sent_wall_s - wall0_s) * US_PER_S)
        self._presend_us.append((presend_wall_s - wall0_s) * US_PER_S)
        self._decode_us.append(decode_s * US_PER_S)
        self._controller_us.append(law_us)

    def stop(self) -> None:
        """The loop ended: the CPU time per tick is taken now."""
        if self._first_cpu_s is None or self.ticks == 0:
            return
        user_s, system_s = _cpu_times_s()
        self._cpu_us_per_tick = (
            (user_s + system_s - sum(self._first_cpu_s)) / self.ticks * US_PER_S,
            (system_s - self._first_cpu_s[1]) / self.ticks * US_PER_S,
        )

    def fill(self, report: Any) -> None:
        """Put the figures into a :class:`~companion.runtime.report.FlightReport`."""
        if self.first is not None and self.last is not None:
            report.sim_s = self.last[0] - self.first[0]
            report.wall_s = self.last[1] - self.first[1]
        if self._cpu_us_per_tick is not None:
            report.extra["cpu_us_per_tick"] = self._cpu_us_per_tick[0]
            report.extra["system_cpu_us_per_tick"] = self._cpu_us_per_tick[1]
        if self._compute_us:
            report.compute_us_median = float(np.median(self._compute_us))
            report.extra["controller_us_median"] = float(np.median(self._controller_us))
            report.extra["controller_us_mean"] = float(np.mean(self._controller_us))
            report.extra["presend_us_median"] = float(np.median(self._presend_us))
            report.extra["decode_us_median"] = float(np.median(self._decode_us))

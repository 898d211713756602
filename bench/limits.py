"""The hard limits of a bench run and the checks each sample gets against them: current,
thrust and a stuck force sensor (pure: a sample and its time in, the breach out; the client
trips on it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from bench import protocol as p
from bench.board_info import BoardInfo
from bench.errors import BenchError, LimitError, StuckSensorError

MA_PER_A = 1000.0
STUCK_MIN_SAMPLES = 3
"""A stuck sensor shows its count on this many samples at least, besides the window."""


@dataclass(frozen=True)
class Limits:
    """Hard limits of a run; a breach stops the motor with :class:`LimitError`."""

    pwm_min_us: int = 1000
    pwm_max_us: int = 2000
    max_thrust_n: float | None = None
    max_current_a: float | None = None
    slew_us_s: float = 1000.0


class SampleMonitor:
    """The limits and the stuck-sensor check, one sample after another: a sensor under the
    running motor that reads the same count for ``stuck_window_s`` is stuck. The samples
    must show it: at least :data:`STUCK_MIN_SAMPLES`, none more than the window after the
    one before (two samples either side of a gap in the stream, a busy host's rig or a
    stalled link, may read the same count by chance; a gap is the sample timeout's
    business)."""

    def __init__(self, limits: Limits, stuck_window_s: float) -> None:
        self.limits = limits
        self.stuck_window_s = stuck_window_s
        self._stuck_since: dict[int, tuple[int, float, float, int]] = {}
        """Per sensor: (its count, since when, the last sample's time, samples showing it)."""

    def check(
        self,
        s: p.Sample,
        now: float,
        info: BoardInfo | None,
        thrust_of: Callable[[p.Sample], float] | None,
    ) -> BenchError | None:
        """The breach one sample shows, or None; ``now`` in the window clock's seconds,
        ``thrust_of`` the thrust (N) of a sample when known."""
        lim = self.limits
        current_a = None if s.current_ma is None else s.current_ma / MA_PER_A
        if (
            lim.max_current_a is not None
            and current_a is not None
            and current_a > lim.max_current_a
        ):
            return LimitError(f"current {current_a:.2f} A above {lim.max_current_a} A")
        if not (s.armed and s.pwm_us > lim.pwm_min_us and info is not None):
            self._stuck_since.clear()
            return None
        if lim.max_thrust_n is not None and thrust_of is not None:
            thrust = thrust_of(s)
            if thrust > lim.max_thrust_n:
                return LimitError(f"thrust {thrust:.2f} N above {lim.max_thrust_n} N")
        for i in info.sensors_of(s.motor) if s.motor else ():
            value = s.adc[i]
            seen = self._stuck_since.get(i)
            if seen is None or seen[0] != value or now - seen[2] > self.stuck_window_s:
                self._stuck_since[i] = (value, now, now, 1)
                continue
            since, count = seen[1], seen[3] + 1
            self._stuck_since[i] = (value, since, now, count)
            if now - since >= self.stuck_window_s and count >= STUCK_MIN_SAMPLES:
                return StuckSensorError(
                    f"sensor {i + 1} has read {value} counts for {now - since:.2f} s"
                    f" while motor {s.motor} runs at {s.pwm_us} us"
                )
        return None

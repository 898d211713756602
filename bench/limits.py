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
    running motor that reads the same count for ``stuck_window_s`` is stuck."""

    def __init__(self, limits: Limits, stuck_window_s: float) -> None:
        self.limits = limits
        self.stuck_window_s = stuck_window_s
        self._stuck_since: dict[int, tuple[int, float]] = {}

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
            if seen is None or seen[0] != value:
                self._stuck_since[i] = (value, now)
            elif now - seen[1] >= self.stuck_window_s:
                return StuckSensorError(
                    f"sensor {i + 1} has read {value} counts for {now - seen[1]:.2f} s"
                    f" while motor {s.motor} runs at {s.pwm_us} us"
                )
        return None

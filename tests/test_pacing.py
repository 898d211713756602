"""The bench's paced loop: deadlines on a simulated clock, missed ones skipped and counted."""

import pytest

from bench.pacing import PacedLoop
from companion.scheduler import SchedulerError


class SimClock:
    """A clock that only moves when slept on (or when a test moves it)."""

    def __init__(self) -> None:
        self.now_s = 10.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now_s += s


def test_wait_returns_at_each_deadline_whatever_the_work_took():
    clock = SimClock()
    loop = PacedLoop(0.1, clock, clock.sleep)
    times = []
    for work_s in (0.0, 0.03, 0.07):
        clock.now_s += work_s
        times.append(loop.wait())
    assert times == pytest.approx([10.1, 10.2, 10.3])
    assert loop.overruns == 0


def test_a_cycle_past_later_deadlines_skips_them_and_counts_them():
    clock = SimClock()
    loop = PacedLoop(0.1, clock, clock.sleep)
    clock.now_s += 0.35  # past the deadlines at 10.1, 10.2 and 10.3
    assert loop.wait() == pytest.approx(10.35)  # late: no sleep
    assert loop.overruns == 2
    assert loop.wait() == pytest.approx(10.4)  # back on the grid, no burst


def test_a_bad_period_is_refused():
    with pytest.raises(SchedulerError, match="period_s"):
        PacedLoop(0.0)

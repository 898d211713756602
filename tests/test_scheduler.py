"""The deadline scheduler: ticks on deadlines, overruns and missed ticks, no drift."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.scheduler import DeadlineScheduler, SchedulerError

PERIOD = 0.004


def test_every_deadline_on_time_is_one_tick_without_overruns():
    sched = DeadlineScheduler(PERIOD, start_s=0.0)
    ticks = [sched.poll(k * PERIOD) for k in range(1000)]
    assert all(t is not None for t in ticks)
    assert [t.index for t in ticks] == list(range(1000))
    assert sched.overruns == 0 and sched.missed_ticks == 0


def test_times_between_deadlines_are_not_due():
    sched = DeadlineScheduler(PERIOD, start_s=1.0)
    assert sched.poll(0.999) is None
    assert sched.poll(1.0).index == 0
    assert sched.poll(1.001) is None
    assert sched.poll(1.0039) is None
    assert sched.poll(1.004).index == 1


def test_a_late_tick_skips_the_passed_deadlines_and_counts_them():
    sched = DeadlineScheduler(PERIOD, start_s=0.0)
    sched.poll(0.0)
    tick = sched.poll(3.5 * PERIOD)
    assert tick.index == 3 and tick.missed == 2
    assert tick.lateness_s == pytest.approx(0.5 * PERIOD)
    assert sched.overruns == 1 and sched.missed_ticks == 2
    assert sched.poll(4 * PERIOD).missed == 0


def test_work_finishing_after_the_next_deadline_is_one_overrun():
    sched = DeadlineScheduler(1.0, start_s=0.0)
    sched.poll(0.0)
    assert sched.finish(0.5) is False
    assert sched.overruns == 0
    sched.poll(1.0)
    assert sched.finish(3.5) is True
    # The deadline that passed meanwhile is a miss, but the same overrun.
    tick = sched.poll(3.6)
    assert tick.missed == 1
    assert sched.overruns == 1 and sched.missed_ticks == 1


def test_a_clock_going_back_is_never_due():
    sched = DeadlineScheduler(PERIOD, start_s=0.0)
    sched.poll(0.1)
    assert sched.poll(0.05) is None
    assert sched.poll(0.104) is not None


def test_first_poll_fixes_the_start_when_none_is_given():
    sched = DeadlineScheduler(0.5)
    assert not sched.started
    assert sched.poll(7.25).index == 0
    assert sched.start_s == 7.25
    assert sched.next_deadline_s() == 7.75
    assert sched.time_to_next_s(7.5) == pytest.approx(0.25)


def test_millisecond_telemetry_stamps_land_on_deadlines_without_drift():
    # 250 Hz from whole-millisecond stamps over ten minutes: no tick lost to rounding.
    sched = DeadlineScheduler(1 / 250)
    n = 250 * 600
    due = sum(sched.poll(ms / 1000) is not None for ms in range(0, 4 * n, 4))
    assert due == n
    assert sched.missed_ticks == 0


@pytest.mark.parametrize("period", [0.0, -1.0, math.nan, math.inf])
def test_impossible_periods_are_refused(period):
    with pytest.raises(SchedulerError):
        DeadlineScheduler(period)


def test_non_finite_time_is_refused():
    with pytest.raises(SchedulerError):
        DeadlineScheduler(PERIOD).poll(math.nan)


@given(st.lists(st.floats(0.0, 10.0, allow_nan=False), min_size=1, max_size=200))
def test_ticks_plus_missed_account_for_every_deadline_passed(times):
    times = sorted(times)
    sched = DeadlineScheduler(0.1, start_s=0.0)
    last = None
    for t in times:
        tick = sched.poll(t)
        if tick is not None:
            last = tick
            assert tick.deadline_s <= t + 1e-6
            assert tick.lateness_s < 0.1 + 1e-6
    assert last is not None
    assert sched.ticks + sched.missed_ticks == last.index + 1

"""sitl.server.clock: the real-time clock's deadlines, overruns and re-anchoring (pure)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.server.clock import MAX_CATCH_UP_S, RealtimeClock

# binary fractions, so that the wall times below are exact and floor() sees no rounding
RATE = 1024.0  # physics ticks per wall second
PERIOD_S = 4 / RATE
TICK_S = 1 / RATE


def test_no_ticks_before_the_first_deadline_then_the_ticks_the_wall_time_covers():
    clock = RealtimeClock(RATE, PERIOD_S)
    clock.start(8.0, 0)
    assert clock.ticks_due(8.0 + 2 * TICK_S, 0) == 0
    assert clock.ticks_due(8.0 + PERIOD_S, 0) == 4
    assert clock.next_deadline == 8.0 + 2 * PERIOD_S
    assert (clock.overruns, clock.resyncs) == (0, 0)


def test_a_wake_up_late_by_more_than_a_period_counts_an_overrun_and_catches_up():
    clock = RealtimeClock(RATE, PERIOD_S)
    clock.start(0.0, 0)
    assert clock.ticks_due(10 * TICK_S, 0) == 10
    assert clock.overruns == 1 and clock.resyncs == 0
    assert clock.next_deadline == 3 * PERIOD_S


def test_a_lag_beyond_the_catch_up_limit_is_dropped_and_the_clock_re_anchors():
    clock = RealtimeClock(RATE, PERIOD_S)
    clock.start(0.0, 0)
    due = clock.ticks_due(2.0, 0)
    assert due == round(MAX_CATCH_UP_S * RATE)
    assert clock.resyncs == 1
    # after re-anchoring, time runs on from the wake-up, not from the start
    assert clock.ticks_due(2.0 + PERIOD_S, due) == 4


def test_the_speed_factor_scales_ticks_per_wall_second():
    clock = RealtimeClock(3 * RATE, PERIOD_S / 3)
    clock.start(0.0, 0)
    assert clock.ticks_due(PERIOD_S, 0) == 12


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 20), min_size=1, max_size=60))
def test_deadlines_stay_ahead_and_ticks_follow_the_wall_clock(gaps_ticks):
    clock = RealtimeClock(RATE, PERIOD_S)
    clock.start(0.0, 0)
    now, tick = 0.0, 0
    for gap in gaps_ticks:
        now += gap * TICK_S
        tick += clock.ticks_due(now, tick)
        assert clock.next_deadline > now - 1e-12
    if clock.resyncs == 0:
        # behind the wall time by less than one wake-up period, never ahead of it
        assert 0 <= now * RATE - tick < PERIOD_S * RATE

"""The lock-step pacing policy's decisions (sitl/server/lockstep.py): pure, times in."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.server.lockstep import STAMP_RESOLUTION_S, Lockstep, Pace

TIMEOUT_S = 5.0
PERIOD_S = 0.004
HEARTBEAT_S = 1.0
SYSTEM = 1


def _lockstep(period_s: float = PERIOD_S, now_s: float = 100.0) -> Lockstep:
    return Lockstep(TIMEOUT_S, period_s, HEARTBEAT_S, now_s)


def test_the_clock_stands_while_disarmed_however_long_no_setpoint_comes():
    ls = _lockstep()
    assert ls.pace(100.0 + 10 * TIMEOUT_S, armed=False, on_ground=True) is Pace.STANDS


def test_armed_the_clock_stands_until_the_timeout_then_free_runs():
    ls = _lockstep()
    assert ls.pace(100.0 + TIMEOUT_S, armed=True, on_ground=False) is Pace.STANDS
    assert ls.free_run_at_s == pytest.approx(100.0 + TIMEOUT_S)
    pace = ls.pace(100.0 + TIMEOUT_S + 0.01, armed=True, on_ground=False)
    assert pace is Pace.FREE_RUN_BEGINS and pace.clock_runs
    assert ls.free_running
    assert ls.pace(200.0, armed=True, on_ground=False) is Pace.FREE_RUNS


def test_the_free_run_lasts_until_disarmed_on_the_ground():
    ls = _lockstep()
    ls.pace(200.0, armed=True, on_ground=False)
    # disarmed in the air (a failsafe's descent): still running
    assert ls.pace(201.0, armed=False, on_ground=False) is Pace.FREE_RUNS
    pace = ls.pace(202.0, armed=False, on_ground=True)
    assert pace is Pace.FREE_RUN_ENDS and not pace.clock_runs
    assert ls.pace(203.0, armed=False, on_ground=True) is Pace.STANDS


def test_start_counts_the_timeout_from_the_start_of_serving():
    ls = _lockstep(now_s=0.0)
    ls.start(100.0)
    assert ls.pace(100.0 + TIMEOUT_S, armed=True, on_ground=True) is Pace.STANDS


def test_a_step_ends_a_free_run_and_restarts_the_timeout():
    ls = _lockstep()
    ls.pace(200.0, armed=True, on_ground=False)
    assert ls.stepped(201.0) is True
    assert not ls.free_running
    assert ls.stepped(201.004) is False
    assert ls.free_run_at_s == pytest.approx(201.004 + TIMEOUT_S)
    assert ls.pace(201.004 + TIMEOUT_S, armed=True, on_ground=False) is Pace.STANDS


def test_the_same_nonzero_stamp_from_the_same_system_is_a_resend():
    ls = _lockstep()
    assert ls.is_resend(SYSTEM, 40, 100.1) is False
    assert ls.is_resend(SYSTEM, 40, 100.2) is True
    assert ls.is_resend(SYSTEM, 44, 100.3) is False
    assert ls.is_resend(SYSTEM + 1, 44, 100.4) is False  # another system: its own step
    assert ls.is_resend(SYSTEM, 44, 100.5) is False  # the last step was the other system's


def test_a_resend_is_a_sign_of_life_that_postpones_the_free_run():
    ls = _lockstep()
    ls.is_resend(SYSTEM, 40, 100.0)
    assert ls.is_resend(SYSTEM, 40, 100.0 + TIMEOUT_S) is True
    assert ls.pace(100.0 + 1.5 * TIMEOUT_S, armed=True, on_ground=False) is Pace.STANDS


@given(st.integers(min_value=0, max_value=255), st.integers(min_value=1, max_value=2**32 - 1))
def test_a_stamp_repeated_after_a_different_one_is_never_a_resend(system, stamp_ms):
    ls = _lockstep()
    ls.is_resend(system, stamp_ms, 100.0)
    ls.is_resend(system, stamp_ms + 1, 100.0)
    assert ls.is_resend(system, stamp_ms, 100.0) is False


def test_stamp_zero_is_stepped_every_time():
    ls = _lockstep()
    assert [ls.is_resend(SYSTEM, 0, 100.0) for _ in range(3)] == [False] * 3


def test_no_resends_when_a_period_is_shorter_than_a_stamp():
    ls = _lockstep(period_s=STAMP_RESOLUTION_S / 2)
    assert not ls.stamps_tell_steps
    assert [ls.is_resend(SYSTEM, 40, 100.0) for _ in range(3)] == [False] * 3


def test_no_resends_while_free_running():
    ls = _lockstep()
    ls.is_resend(SYSTEM, 40, 100.0)
    ls.pace(200.0, armed=True, on_ground=False)
    assert ls.is_resend(SYSTEM, 40, 200.1) is False


def test_wall_heartbeats_stop_while_a_client_steps_and_resume_a_period_after():
    ls = _lockstep()
    assert ls.wall_heartbeats(100.0)  # nobody stepped yet
    ls.stepped(110.0)
    assert not ls.wall_heartbeats(110.0 + HEARTBEAT_S)
    assert ls.wall_heartbeats(110.0 + HEARTBEAT_S + 0.01)

"""The telemetry plausibility gate: bounds, steps against the last state that passed."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.state import VehicleState
from companion.telemetry_gate import (
    FollowMonitor,
    GateLimits,
    TelemetryGate,
    check_bounds,
    check_step,
    quat_angle_rad,
)

LIMITS = GateLimits()


def _state(t_s=1.0, pos=(0.0, 0.0, 1.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rate=(0,) * 3):
    return VehicleState(
        t_s, np.array(pos, float), np.array(vel, float), np.array(euler, float),
        np.array(rate, float),
    )  # fmt: skip


def test_a_hovering_state_passes():
    assert check_bounds(_state(), LIMITS).ok


@pytest.mark.parametrize(
    ("field", "value", "word"),
    [
        ("pos", (1e30, 0.0, 1.0), "position"),
        ("vel", (0.0, 0.0, -1e30), "velocity"),
        ("euler", (1e30, 0.0, 0.0), "Euler"),
        ("euler", (0.0, 2.0, 0.0), "Euler"),
        ("rate", (0.0, 0.0, 1e30), "body rate"),
        ("pos", (math.nan, 0.0, 1.0), "not finite"),
    ],
)
def test_finite_but_impossible_numbers_fail_the_bounds(field, value, word):
    verdict = check_bounds(_state(**{field: value}), LIMITS)
    assert not verdict.ok and word in verdict.reason


def test_a_clock_a_thousand_seconds_ahead_fails():
    verdict = check_step(_state(1.0), 10.0, _state(1001.0), 10.001, LIMITS)
    assert not verdict.ok and "time jumped" in verdict.reason


def test_a_lockstep_clock_faster_than_the_wall_passes():
    # 4 ms of vehicle time in 0.1 ms of wall time: a lock-step simulator at 40x.
    assert check_step(_state(1.0), 10.0, _state(1.004), 10.0001, LIMITS).ok


def test_time_that_does_not_move_forward_fails():
    assert not check_step(_state(1.0), 10.0, _state(1.0), 10.1, LIMITS).ok


def test_a_position_jump_beyond_the_speed_bound_fails_and_noise_passes():
    prev = _state(1.0)
    assert check_step(prev, 0.0, _state(1.004, pos=(0.3, 0.0, 1.0)), 0.004, LIMITS).ok
    verdict = check_step(prev, 0.0, _state(1.004, pos=(5.0, 0.0, 1.0)), 0.004, LIMITS)
    assert not verdict.ok and "position jumped" in verdict.reason


def test_an_attitude_jump_beyond_the_rate_bound_fails():
    prev = _state(1.0)
    verdict = check_step(prev, 0.0, _state(1.004, euler=(math.pi, 0.0, 0.0)), 0.004, LIMITS)
    assert not verdict.ok and "attitude jumped" in verdict.reason


@given(st.floats(-math.pi, math.pi), st.floats(-0.2, 0.2))
def test_yaw_across_the_wrap_is_a_small_step(yaw, step):
    wrapped = (yaw + step + math.pi) % (2 * math.pi) - math.pi
    prev = _state(1.0, euler=(0.0, 0.0, yaw))
    assert check_step(prev, 0.0, _state(1.004, euler=(0.0, 0.0, wrapped)), 0.004, LIMITS).ok


def test_the_gate_compares_with_the_last_state_that_passed():
    gate = TelemetryGate()
    assert gate.check(_state(1.0), 0.0).ok
    assert not gate.check(_state(1.004, pos=(1e30, 0.0, 1.0)), 0.004).ok
    # The spoofed state is not remembered: the next genuine one is judged against 1.0 s.
    assert gate.check(_state(1.008), 0.008).ok
    assert (gate.passed, gate.failed) == (2, 1)


def test_limits_must_be_positive():
    with pytest.raises(ValueError, match="max_speed_m_s"):
        GateLimits(max_speed_m_s=-1.0)


# ----- FollowMonitor ----------------------------------------------------------------------

LEVEL = [1.0, 0.0, 0.0, 0.0]


def test_an_echo_of_a_recent_setpoint_follows():
    monitor = FollowMonitor()
    for k in range(5):
        monitor.sent_motors([0.5 + 0.01 * k] * 4, 1.0)
    assert monitor.reported_motors([0.51] * 4, 1.0).ok
    monitor.sent_attitude(LEVEL, 0.4)
    assert monitor.reported_attitude([0.999, 0.04, 0.0, 0.0], 0.45).ok


def test_two_echoes_in_a_row_of_something_never_sent_do_not_follow():
    monitor = FollowMonitor()
    monitor.sent_motors([0.5] * 4, 1.0)
    assert monitor.reported_motors([0.5] * 4, 1.0).ok
    assert monitor.reported_motors([0.3] * 4, 1.0).ok  # one miss: a report in flight
    verdict = monitor.reported_motors([0.3] * 4, 1.0)
    assert not verdict.ok and "motor outputs" in verdict.reason


def test_an_inverted_attitude_target_does_not_follow_and_forget_clears_the_history():
    monitor = FollowMonitor()
    monitor.sent_attitude(LEVEL, 0.4)
    assert monitor.reported_attitude(LEVEL, 0.4).ok
    inverted = [0.0, 1.0, 0.0, 0.0]
    monitor.reported_attitude(inverted, 0.4)
    assert not monitor.reported_attitude(inverted, 0.4).ok
    monitor.forget()
    assert monitor.reported_attitude(inverted, 0.4).ok  # nothing sent: nothing to judge


@given(
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: sum(v * v for v in q) > 0.01
    )
)
def test_a_quaternion_and_its_negative_are_the_same_attitude(q):
    assert quat_angle_rad(q, [-v for v in q]) == pytest.approx(0.0, abs=1e-6)


def test_a_report_long_after_the_last_command_is_not_judged():
    monitor = FollowMonitor()
    monitor.sent_motors([0.5] * 4, 1.0)
    assert monitor.reported_motors([0.5] * 4, 1.0).ok
    for _ in range(3):  # the vehicle holds level on its own once the command expired
        assert monitor.reported_motors([0.3] * 4, 1.1).ok


def test_outputs_off_fail_at_once_but_only_once_the_vehicle_followed():
    monitor = FollowMonitor()
    monitor.sent_motors([0.2] * 4, 1.0)
    assert monitor.reported_motors([0.0] * 4, 1.0).ok  # the echo of before the arming
    assert monitor.reported_motors([0.2] * 4, 1.0).ok
    verdict = monitor.reported_motors([0.0] * 4, 1.0)
    assert not verdict.ok and verdict.reason.startswith("motor outputs off")


def test_a_real_time_vehicle_reporting_zero_commands_while_armed_is_not_judged():
    monitor = FollowMonitor(expiring=True)
    monitor.sent_motors([0.3] * 4, 1.0)
    assert monitor.reported_motors([0.3] * 4, 1.0).ok
    for _ in range(3):  # an expired command: zeros reported, the vehicle holds level itself
        assert monitor.reported_motors([0.0] * 4, 1.0).ok
    verdict = monitor.reported_motors([-1.0] * 4, 1.0)  # pwm 0: disarmed
    assert not verdict.ok and verdict.reason.startswith("motor outputs off")

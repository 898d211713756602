"""The telemetry plausibility gate: bounds, steps against the last state that passed."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.state import VehicleState
from companion.telemetry_gate import GateLimits, TelemetryGate, check_bounds, check_step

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

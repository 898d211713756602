"""The take-off reference shared by companion fly and the harness."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import TrajectoryPoint, wrap_angle_rad
from companion.takeoff import LIFTOFF_HEIGHT_M, Takeoff
from companion.trajectory import SEPTIC_PEAK_SPEED, transition_duration_s


def _start(pos, yaw):
    z = np.zeros(3)
    return TrajectoryPoint(0.0, np.array(pos, dtype=float), z, z, z, z, yaw, 0.0, 0.0)


def test_climb_peak_speed_stays_at_the_limit():
    plan = Takeoff.plan(np.zeros(3), 0.0, _start((0.0, 0.0, 6.0), 0.0), speed_m_s=0.8, min_s=1.0)
    times = np.linspace(0.0, plan.climb.duration_s, 2001)
    speed = max(float(np.linalg.norm(plan.sample(t).vel_nwu_m_s)) for t in times)
    assert speed == pytest.approx(0.8, rel=1e-3)
    assert plan.climb.duration_s == pytest.approx(SEPTIC_PEAK_SPEED * 6.0 / 0.8)


def test_short_climb_takes_the_minimum_time_and_settles_at_the_start():
    plan = Takeoff.plan(np.array([1.0, 2.0, 0.0]), 0.0, _start((1.0, 2.0, 0.5), 0.3), settle_s=1.0)
    assert plan.climb.duration_s == transition_duration_s(0.5, 0.8, 2.0) == 2.0
    assert plan.duration_s == pytest.approx(3.0)
    for t in (2.0, 2.5, 3.0, 10.0):
        p = plan.sample(t)
        assert np.allclose(p.pos_nwu_m, (1.0, 2.0, 0.5))
        assert np.allclose(p.vel_nwu_m_s, 0.0) and p.yaw_rad == pytest.approx(0.3)


def test_heading_turns_the_short_way_and_reports_the_shift():
    plan = Takeoff.plan(np.zeros(3), 3.0, _start((0.0, 0.0, 1.5), -3.0))
    # from +3 rad to -3 rad the short way is +0.28 rad, through pi
    assert plan.climb.end_yaw_rad == pytest.approx(3.0 + (2 * math.pi - 6.0))
    assert plan.yaw_shift_rad == pytest.approx(2 * math.pi)


def test_lifted_only_above_the_liftoff_height_over_the_resting_point():
    plan = Takeoff.plan(np.array([0.0, 0.0, 0.3]), 0.0, _start((0.0, 0.0, 1.5), 0.0))
    assert not plan.lifted(np.array([5.0, 5.0, 0.3 + LIFTOFF_HEIGHT_M]))
    assert plan.lifted(np.array([0.0, 0.0, 0.3 + LIFTOFF_HEIGHT_M + 1e-3]))


@settings(max_examples=200, deadline=None)
@given(st.floats(-100.0, 100.0, allow_nan=False))
def test_wrapped_angle_is_in_range_and_the_same_direction(angle):
    w = wrap_angle_rad(angle)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(angle), abs=1e-9)

"""companion.runtime.references: the brake, the landing descent, the shifted trajectory and
the follower with its prefetch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control import TrajectoryPoint
from companion.runtime.references import (
    Brake,
    ReferenceFollower,
    landing_descent,
    yaw_shifted,
)
from companion.trajectory import FigureEight

EIGHT = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8, ramp_s=0.5)
PERIOD_MS = 4


def _moving_point() -> TrajectoryPoint:
    return TrajectoryPoint(
        0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, -0.5, 0.0]), np.array([0.2, 0, 0]),
        np.zeros(3), np.zeros(3), 0.0, 0.4, 0.0,
    )  # fmt: skip


def test_brake_stops_a_moving_reference_smoothly():
    start = TrajectoryPoint(
        0.0, np.zeros(3), np.array([1.0, -0.5, 0.0]), np.array([0.2, 0, 0]), np.zeros(3),
        np.zeros(3), 0.0, 0.4, 0.0,
    )  # fmt: skip
    brake = Brake(start, 1.0)
    p0 = brake.sample(0.0)
    np.testing.assert_allclose(p0.vel_nwu_m_s, start.vel_nwu_m_s, atol=1e-12)
    np.testing.assert_allclose(p0.acc_nwu_m_s2, start.acc_nwu_m_s2, atol=1e-12)
    end = brake.sample(1.0)
    np.testing.assert_allclose(end.pos_nwu_m, [0.5, -0.25, 0.0], atol=1e-12)
    np.testing.assert_allclose(end.vel_nwu_m_s, 0.0, atol=1e-12)
    assert end.yaw_rate_rad_s == pytest.approx(0.0, abs=1e-12)
    # velocity is the derivative of position
    h = 1e-6
    fd = (brake.sample(0.3 + h).pos_nwu_m - brake.sample(0.3 - h).pos_nwu_m) / (2 * h)
    np.testing.assert_allclose(fd, brake.sample(0.3).vel_nwu_m_s, atol=1e-6)


def test_the_landing_descent_brakes_then_descends_to_the_ground_at_the_set_speed():
    start = _moving_point()
    fn, duration_s = landing_descent(start, ground_z_m=-0.15, brake_s=1.0, descent_speed_m_s=0.5)
    stop = Brake(start, 1.0)
    np.testing.assert_allclose(fn(0.0).pos_nwu_m, start.pos_nwu_m, atol=1e-12)
    np.testing.assert_allclose(fn(1.0 - 1e-9).pos_nwu_m, stop.end_pos_nwu_m, atol=1e-6)
    end = fn(duration_s)
    np.testing.assert_allclose(end.pos_nwu_m, [*stop.end_pos_nwu_m[:2], -0.15], atol=1e-9)
    assert end.yaw_rad == pytest.approx(stop.end_yaw_rad)
    # 1.15 m down at 0.5 m/s takes at least 2.3 s after the brake
    assert duration_s - 1.0 >= 1.15 / 0.5 - 1e-9
    mid = fn(1.0 + (duration_s - 1.0) / 2)
    assert -0.15 < mid.pos_nwu_m[2] < stop.end_pos_nwu_m[2]


def test_a_shifted_trajectory_turns_only_the_heading():
    shifted = yaw_shifted(EIGHT, 0.7)
    for t_s in (0.0, 1.3, 4.2):
        a, b = EIGHT.sample(t_s), shifted(t_s)
        np.testing.assert_array_equal(a.pos_nwu_m, b.pos_nwu_m)
        np.testing.assert_array_equal(a.vel_nwu_m_s, b.vel_nwu_m_s)
        assert b.yaw_rad == pytest.approx(a.yaw_rad + 0.7)
    assert yaw_shifted(EIGHT, 0.0) == EIGHT.sample


def _recording(asked: list[float]):
    """The figure-eight's sample, noting each time it is asked for."""

    def sample(t_s):
        asked.append(t_s)
        return EIGHT.sample(t_s)

    return sample


def test_a_prefetched_reference_is_the_reference_the_tick_would_compute():
    follower = ReferenceFollower(PERIOD_MS)
    asked: list[float] = []
    sample = _recording(asked)
    follower.follow(sample, 10.0, EIGHT.duration_s)
    follower.prefetch(11.0)  # the next state is expected at 11.004 s
    t_next = 11004 / 1000.0  # as the link stamps states: whole milliseconds
    ahead = follower.at(t_next)
    assert len(asked) == 1  # served from the prefetch
    direct = EIGHT.sample(t_next - 10.0)
    np.testing.assert_array_equal(ahead.pos_nwu_m, direct.pos_nwu_m)
    assert ahead.t_s == direct.t_s
    # A state at another time gets its own point.
    follower.prefetch(11.0)
    other = follower.at(11.5)
    assert len(asked) == 3
    np.testing.assert_array_equal(other.pos_nwu_m, EIGHT.sample(1.5).pos_nwu_m)
    assert follower.end_s == pytest.approx(10.0 + EIGHT.duration_s)


def test_without_whole_millisecond_periods_nothing_is_prefetched():
    follower = ReferenceFollower(None)
    asked: list[float] = []
    sample = _recording(asked)
    follower.follow(sample, 0.0, math.inf)
    follower.prefetch(1.0)
    assert asked == []

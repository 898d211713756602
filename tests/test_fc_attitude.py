"""sitl.fc.attitude: PX4's attitude controller, the rate loop and the quaternion helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion import frames
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.fc.attitude import RateController, body_z, quat_from_thrust_yaw, yaw_of

VEHICLE = load_vehicle(default_truth_path())
angles = st.floats(-3.0, 3.0)
tilts = st.floats(-1.2, 1.2)


def test_attitude_controller_is_zero_at_the_target_and_turns_towards_it():
    q = (1.0, 0.0, 0.0, 0.0)
    assert fcm.attitude_rate_setpoint(q, q, (6.5, 6.5, 2.8)) == pytest.approx((0.0, 0.0, 0.0))
    small_roll = tuple(frames.quat_from_euler(np.array([0.05, 0.0, 0.0])))
    rate = fcm.attitude_rate_setpoint(q, small_roll, (6.5, 6.5, 2.8))
    assert rate[0] == pytest.approx(6.5 * 0.05, rel=0.02)
    small_yaw = tuple(frames.quat_from_euler(np.array([0.0, 0.0, 0.05])))
    rate = fcm.attitude_rate_setpoint(q, small_yaw, (6.5, 6.5, 2.8))
    assert rate[2] == pytest.approx(2.8 * 0.05, rel=0.05)
    assert abs(rate[0]) < 1e-9 and abs(rate[1]) < 1e-9


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(0.2, 1.0), angles)
def test_thrust_and_yaw_attitude_points_body_z_along_the_thrust_and_keeps_the_heading(
    tx: float, ty: float, tz: float, yaw: float
) -> None:
    q = quat_from_thrust_yaw((tx, ty, tz), yaw)
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    assert body_z(q) == pytest.approx((tx / n, ty / n, tz / n), abs=1e-9)
    assert sum(v * v for v in q) == pytest.approx(1.0)
    if tx == 0.0 and ty == 0.0:
        assert yaw_of(q) == pytest.approx(yaw, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(tilts, tilts, angles)
def test_yaw_of_is_the_euler_yaw_of_companion_frames(roll: float, pitch: float, yaw: float):
    q = frames.quat_from_euler(np.array([roll, pitch, yaw]))
    assert yaw_of(q.tolist()) == pytest.approx(float(frames.euler_from_quat(q)[2]), abs=1e-12)


def test_rate_loop_asks_no_torque_at_rest_on_target_and_pushes_toward_the_setpoint():
    loop = RateController(VEHICLE.inertia_kg_m2)
    assert loop.torque_flu_n_m(0.004, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], False) == (0.0, 0.0, 0.0)
    torque = loop.torque_flu_n_m(0.004, [0.0, 0.0, 0.0], [1.0, -1.0, 0.5], False)
    assert torque[0] > 0.0 and torque[1] < 0.0 and torque[2] > 0.0


def test_rate_loop_integrates_in_the_air_not_on_the_ground_and_reset_forgets():
    in_air, landed = RateController(VEHICLE.inertia_kg_m2), RateController(VEHICLE.inertia_kg_m2)
    for _ in range(50):
        first = in_air.torque_flu_n_m(0.004, [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], False)
        ground = landed.torque_flu_n_m(0.004, [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], True)
    assert first[0] > ground[0] > 0.0
    in_air.reset()
    fresh = RateController(VEHICLE.inertia_kg_m2)
    assert in_air.torque_flu_n_m(0.004, [0.1, 0.0, 0.0], [0.5, 0.0, 0.0], False) == (
        fresh.torque_flu_n_m(0.004, [0.1, 0.0, 0.0], [0.5, 0.0, 0.0], False)
    )

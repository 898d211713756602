"""The SITL plant's drag, eq (8): against the velocity relative to the air."""

from __future__ import annotations

import math

import numpy as np
from plant_cases import (
    VEHICLE,
)

from companion.frames import rotation_from_quat
from sitl.plant import Plant
from sitl.plant.drag import air_velocity_flu_m_s, drag_force_flu_n
from sitl.wind import Wind, WindConfig


def test_drag_opposes_the_velocity_relative_to_the_air_per_body_axis():
    plant = Plant(VEHICLE)
    yaw = 0.7
    plant.reset(pos_nwu_m=(0.0, 0.0, 50.0), yaw_rad=yaw, vel_nwu_m_s=(4.0, -3.0, 1.0))
    plant.step(np.zeros(4), armed=False)
    s = plant.state
    rot = rotation_from_quat(s.quat_nwu_flu)
    # the step's velocity is the mean of start and end to first order; use the start
    air_flu = rot.T @ np.array([4.0, -3.0, 1.0])
    expected = -VEHICLE.drag_coefficient_n_s2_m2 * air_flu * np.abs(air_flu) / VEHICLE.mass_kg
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, expected, rtol=1e-2)
    assert plant.specific_force_flu_m_s2 @ air_flu < 0.0


def test_still_vehicle_in_wind_is_pushed_downwind():
    # an east wind (from pi/2) blows towards the west, +y NWU
    wind = Wind(
        WindConfig.from_mean_speed(6.0, heading_from_rad=math.pi / 2), np.random.default_rng(0)
    )
    plant = Plant(VEHICLE, wind=wind)
    plant.reset(pos_nwu_m=(0.0, 0.0, 30.0), hovering=True)
    plant.step(plant.hover_command(), armed=True)
    wind_now = plant.wind_nwu_m_s
    assert wind_now[1] > 5.0 and abs(wind_now[0]) < 1e-9
    rot = rotation_from_quat(plant.state.quat_nwu_flu)
    drag_nwu = rot @ plant.specific_force_flu_m_s2 - [0.0, 0.0, VEHICLE.gravity_m_s2]
    assert drag_nwu[1] > 0.0
    plant.advance(1.0, plant.hover_command(), armed=True)
    assert plant.state.vel_nwu_m_s[1] > 0.5


def test_drag_is_quadratic_and_opposes_the_air_velocity_per_axis():
    k = (0.1, 0.2, 0.3)
    va = np.array([2.0, -1.0, 0.5])
    np.testing.assert_allclose(drag_force_flu_n(va, k), [-0.4, 0.2, -0.075])
    np.testing.assert_allclose(drag_force_flu_n(2.0 * va, k), 4.0 * drag_force_flu_n(va, k))


def test_air_velocity_is_the_vehicle_velocity_minus_wind_in_body_axes():
    yaw_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    # heading west (+y NWU) at 3 m/s into a 1 m/s wind from the west: 4 m/s forward airspeed
    np.testing.assert_allclose(
        air_velocity_flu_m_s(yaw_90, [0.0, 3.0, 0.0], [0.0, -1.0, 0.0]), [4.0, 0.0, 0.0]
    )

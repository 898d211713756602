"""The SITL plant's rotors: thrust curves to speeds, lag, limits, hover allocation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plant_cases import (
    VEHICLE,
    command_for_thrusts,
    hover_thrusts_by_hand,
)

from sitl.plant import Plant, PlantError
from sitl.plant.rotors import command_tuple, hover_thrusts_n, omega2_table, target_speeds_rad_s


def test_exact_hover_allocation_holds_position_for_5_s_within_1_cm():
    thrusts = hover_thrusts_by_hand()
    command = command_for_thrusts(thrusts)
    plant = Plant(VEHICLE)
    np.testing.assert_allclose(plant.hover_thrusts_n(), thrusts, rtol=1e-12)
    np.testing.assert_allclose(plant.hover_command(), command, rtol=1e-12)
    plant.reset(pos_nwu_m=(0.0, 0.0, 2.0), hovering=True)
    plant.advance(5.0, command, armed=True)
    s = plant.state
    assert np.linalg.norm(s.pos_nwu_m - [0.0, 0.0, 2.0]) < 0.01
    assert np.linalg.norm(s.rate_flu_rad_s) < 1e-6
    np.testing.assert_allclose(s.omega_rad_s, np.sqrt(thrusts / VEHICLE.k2_n_s2), rtol=1e-9)
    np.testing.assert_allclose(
        plant.specific_force_flu_m_s2, [0.0, 0.0, VEHICLE.gravity_m_s2], atol=1e-9
    )


def test_ccw_rotors_yaw_the_vehicle_clockwise():
    # eq (2): U3 = k1 (-w1^2 - w2^2 + w3^2 + w4^2); motors 1 and 2 spin ccw
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 10.0), hovering=True)
    thrusts = hover_thrusts_by_hand() * np.array([1.02, 1.02, 1.0, 1.0])
    plant.advance(0.05, command_for_thrusts(thrusts), armed=True)
    assert plant.state.rate_flu_rad_s[2] < -0.05


def test_motor_lag_step_response_has_the_vehicle_time_constant():
    plant = Plant(VEHICLE)
    plant.reset()  # on the ground: the rotors spin, the body stays put
    low = VEHICLE.k2_n_s2 * np.full(4, 200.0) ** 2
    high = VEHICLE.k2_n_s2 * np.full(4, 300.0) ** 2
    plant.advance(1.0, command_for_thrusts(low), armed=True)
    np.testing.assert_allclose(plant.state.omega_rad_s, 200.0, rtol=1e-9)
    tau = VEHICLE.time_constant_s
    plant.advance(tau, command_for_thrusts(high), armed=True)
    expected = 300.0 + (200.0 - 300.0) * math.exp(-1.0)
    np.testing.assert_allclose(plant.state.omega_rad_s, expected, rtol=1e-6)
    assert plant.state.on_ground


def test_motor_limits_while_armed_and_spin_down_when_disarmed():
    plant = Plant(VEHICLE)
    plant.reset()
    plant.advance(0.5, np.zeros(4), armed=True)
    idle = [math.sqrt(m.curve.thrust_n[0] / VEHICLE.k2_n_s2) for m in VEHICLE.motors]
    # the curve's lowest thrust, never below the lower limit
    np.testing.assert_allclose(
        plant.state.omega_rad_s, np.maximum(idle, VEHICLE.omega_min_rad_s), rtol=1e-6
    )
    assert np.all(plant.state.omega_rad_s >= VEHICLE.omega_min_rad_s * (1 - 1e-9))
    plant.advance(0.5, np.ones(4) * 5.0, armed=True)  # clipped to full command
    assert np.all(plant.state.omega_rad_s <= VEHICLE.omega_max_rad_s + 1e-9)
    plant.advance(1.0, np.ones(4), armed=False)
    assert np.all(plant.state.omega_rad_s < 1e-6 * VEHICLE.omega_max_rad_s)


def test_hover_allocation_matches_eq_2_by_hand():
    np.testing.assert_allclose(hover_thrusts_n(VEHICLE), hover_thrusts_by_hand(), rtol=1e-12)


def test_target_speed_at_a_breakpoint_is_sqrt_of_thrust_over_k2_within_limits():
    curve = VEHICLE.motors[0].curve
    span = VEHICLE.pwm_max_us - VEHICLE.pwm_min_us
    table = omega2_table(curve, VEHICLE.pwm_min_us, span, VEHICLE.k2_n_s2)
    mid = len(curve.pwm_us) // 2
    cmd = (curve.pwm_us[mid] - VEHICLE.pwm_min_us) / span
    (w,) = target_speeds_rad_s((cmd,), (table,), 0.0, math.inf)
    assert w == pytest.approx(math.sqrt(curve.thrust_n[mid] / VEHICLE.k2_n_s2), rel=1e-12)
    assert target_speeds_rad_s((cmd,), (table,), 0.0, 0.5 * w) == [0.5 * w]
    with pytest.raises(PlantError):
        target_speeds_rad_s((math.nan,), (table,), 0.0, math.inf)


def test_command_tuple_takes_lists_and_arrays_and_rejects_words():
    assert command_tuple([0, 1, 0.5, 0.25]) == command_tuple(np.array([0, 1, 0.5, 0.25]))
    with pytest.raises(PlantError, match="4 numbers"):
        command_tuple(["a", "b", "c", "d"])

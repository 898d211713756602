"""The SITL plant's rigid body: Euler's equations with the rotors' momentum, principal axes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plant_cases import (
    DT,
    VEHICLE,
    command_for_thrusts,
    torque_by_hand,
)

from companion.frames import rotation_from_quat
from sitl.plant import Plant, PlantState
from sitl.plant.rigid_body import level_at_yaw, principal_axes, rotation_matrix


def test_torque_free_rotation_with_full_tensor_conserves_momentum_and_energy():
    plant = Plant(VEHICLE)
    inertia = VEHICLE.inertia_kg_m2
    plant.reset(pos_nwu_m=(0.0, 0.0, 1e5), rate_flu_rad_s=(1.0, -2.0, 3.0))

    def momentum_and_energy():
        s = plant.state
        rate = s.rate_flu_rad_s
        return rotation_from_quat(s.quat_nwu_flu) @ inertia @ rate, 0.5 * rate @ inertia @ rate

    h0, e0 = momentum_and_energy()
    plant.advance(10.0, np.zeros(4), armed=False)
    h1, e1 = momentum_and_energy()
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-5
    assert abs(e1 - e0) / e0 < 1e-9
    # the rates did change (the full tensor makes the rotation tumble), so this was a real test
    assert np.linalg.norm(plant.state.rate_flu_rad_s - [1.0, -2.0, 3.0]) > 0.5


def test_fast_tumble_conserves_momentum_and_energy():
    # above 10 rad/s a step turns more than 10 mrad: the exact exponential-map branch
    plant = Plant(VEHICLE)
    inertia = VEHICLE.inertia_kg_m2
    rate0 = np.array([15.0, -10.0, 20.0])
    plant.reset(pos_nwu_m=(0.0, 0.0, 1e5), rate_flu_rad_s=rate0)
    h0 = inertia @ rate0
    e0 = 0.5 * rate0 @ inertia @ rate0
    plant.advance(2.0, np.zeros(4), armed=False)
    s = plant.state
    rate = s.rate_flu_rad_s
    h1 = rotation_from_quat(s.quat_nwu_flu) @ inertia @ rate
    # about 27 rad/s: the attitude update's third-order error shows, still tiny
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 5e-5
    assert abs(0.5 * rate @ inertia @ rate - e0) / e0 < 1e-7


def test_rotor_torques_and_gyroscopic_term_give_the_newton_euler_acceleration():
    # an unbalanced rotor set held at steady speed (so no motor acceleration), body spinning
    omega = np.array([330.0, 350.0, 370.0, 310.0])
    command = command_for_thrusts(VEHICLE.k2_n_s2 * omega**2)
    rate0 = np.array([0.4, -0.3, 0.2])
    plant = Plant(VEHICLE)
    plant.set_state(
        PlantState(
            pos_nwu_m=np.array([0.0, 0.0, 50.0]),
            vel_nwu_m_s=np.zeros(3),
            quat_nwu_flu=np.array([1.0, 0.0, 0.0, 0.0]),
            rate_flu_rad_s=rate0,
            omega_rad_s=omega,
            on_ground=False,
        )
    )
    plant.step(command, armed=True)
    np.testing.assert_allclose(plant.state.omega_rad_s, omega, rtol=1e-9)
    inertia = VEHICLE.inertia_kg_m2
    h = np.array([0.0, 0.0, VEHICLE.motor_inertia_kg_m2 * VEHICLE.spin_signs @ omega])
    expected = np.linalg.solve(
        inertia, torque_by_hand(omega) - np.cross(rate0, inertia @ rate0 + h)
    )
    measured = (plant.state.rate_flu_rad_s - rate0) / DT
    np.testing.assert_allclose(measured, expected, rtol=2e-3)


def test_principal_axes_are_a_proper_rotation_that_rebuilds_the_inertia():
    inertia = np.array([[0.03, 0.002, -0.001], [0.002, 0.04, 0.003], [-0.001, 0.003, 0.06]])
    p, d = principal_axes(inertia)
    axes = np.array(p).reshape(3, 3)
    np.testing.assert_allclose(axes @ np.diag(d[:3]) @ axes.T, inertia, atol=1e-15)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    np.testing.assert_allclose(np.array(d[3:]) * d[:3], 1.0)


def test_level_at_yaw_keeps_the_yaw_and_drops_roll_and_pitch():
    yaw, roll = 0.8, 0.3
    tilted = [
        math.cos(yaw / 2) * math.cos(roll / 2),
        math.sin(roll / 2) * math.cos(yaw / 2),
        math.sin(roll / 2) * math.sin(yaw / 2),
        math.cos(roll / 2) * math.sin(yaw / 2),
    ]  # Rz(yaw) Rx(roll): z-y-x Euler angles (yaw, 0, roll), unit
    np.testing.assert_allclose(
        level_at_yaw(tilted), [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], atol=1e-12
    )
    np.testing.assert_allclose(rotation_matrix(level_at_yaw(tilted))[2], [0.0, 0.0, 1.0])

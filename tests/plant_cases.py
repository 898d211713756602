"""Hand-derived references for the SITL plant's tests (tests/test_plant*.py)."""

from __future__ import annotations

import dataclasses

import numpy as np

from companion.vehicle import default_truth_path, load_vehicle

VEHICLE = load_vehicle(default_truth_path())
DT = 1e-3


def no_drag(vehicle=VEHICLE):
    return dataclasses.replace(vehicle, drag_coefficient_n_s2_m2=np.zeros(3))


def hover_thrusts_by_hand(vehicle=VEHICLE) -> np.ndarray:
    """Eq (2)'s allocation in thrusts F_i = k2 w_i^2: zero torque, thrust = weight."""
    pos = vehicle.motor_positions_flu_m
    s = vehicle.spin_signs
    ratio = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
    alloc = np.array([pos[:, 1], -pos[:, 0], -s * ratio, np.ones(4)])
    return np.linalg.solve(alloc, [0.0, 0.0, 0.0, vehicle.mass_kg * vehicle.gravity_m_s2])


def command_for_thrusts(thrusts: np.ndarray, vehicle=VEHICLE) -> np.ndarray:
    pwm = [m.curve.pwm_for_thrust_us(f) for m, f in zip(vehicle.motors, thrusts, strict=True)]
    return np.asarray(vehicle.normalized_from_pwm(np.array(pwm, dtype=float)))


def torque_by_hand(omega: np.ndarray, vehicle=VEHICLE) -> np.ndarray:
    """Sum of r_i x (0, 0, k2 w_i^2) and the yaw reactions -s_i k1 w_i^2, body FLU."""
    torque = np.zeros(3)
    for motor, w in zip(vehicle.motors, omega, strict=True):
        force = np.array([0.0, 0.0, vehicle.k2_n_s2 * w * w])
        torque += np.cross(motor.position_flu_m, force)
        torque[2] -= motor.spin_sign * vehicle.k1_n_m_s2 * w * w
    return torque

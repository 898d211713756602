"""Model of eq (1)-(4): G, Lambda and its derivative, allocation and its saturating inverse."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.frames import rotation_from_euler
from companion.model import (
    Allocation,
    ModelError,
    allocation_matrix,
    body_rates,
    drag_force_nwu,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rates,
    euler_rates_from_body_rates,
    rotational_acceleration,
    state_kinematics,
    thrust_direction,
)
from companion.state import VehicleState
from companion.vehicle import default_truth_path, load_vehicle

VEHICLE = load_vehicle(default_truth_path())
ALLOC = Allocation(VEHICLE)
angles = st.floats(-1.2, 1.2)


@given(angles, angles, st.floats(-3.1, 3.1))
def test_thrust_direction_is_body_z_axis_in_nwu(phi, theta, psi):
    eta = np.array([phi, theta, psi])
    assert np.allclose(thrust_direction(eta), rotation_from_euler(eta)[:, 2], atol=1e-12)


@given(angles, angles, st.floats(-3.1, 3.1), st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2))
def test_euler_rate_matrix_maps_euler_rates_to_body_rates(phi, theta, psi, dp, dt, dy):
    eta = np.array([phi, theta, psi])
    deta = np.array([dp, dt, dy])
    # Body rates from the rotation matrix: skew(Omega) = R^T dR/dt.
    h = 1e-6
    r0 = rotation_from_euler(eta - h * deta)
    r1 = rotation_from_euler(eta + h * deta)
    skew = rotation_from_euler(eta).T @ (r1 - r0) / (2 * h)
    omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    assert np.allclose(euler_rate_matrix(eta) @ deta, omega, atol=1e-6)
    assert np.allclose(euler_rates_from_body_rates(eta, omega), deta, atol=1e-6)


def test_euler_rate_matrix_dot_matches_finite_difference():
    eta = np.array([0.3, -0.2, 1.0])
    deta = np.array([0.5, -0.7, 0.9])
    h = 1e-6
    fd = (euler_rate_matrix(eta + h * deta) - euler_rate_matrix(eta - h * deta)) / (2 * h)
    assert np.allclose(euler_rate_matrix_dot(eta, deta), fd, atol=1e-8)


def test_euler_rates_refuse_gimbal_lock():
    with pytest.raises(ModelError):
        euler_rates_from_body_rates(np.array([0.0, 1.57, 0.0]), np.zeros(3))


def test_allocation_matrix_matches_eq2_signs():
    a = allocation_matrix(VEHICLE)
    k1, k2 = VEHICLE.k1_n_m_s2, VEHICLE.k2_n_s2
    assert np.allclose(a[2], [-k1, -k1, k1, k1])
    assert np.allclose(a[3], [k2] * 4)
    # Motor 1 is front-right: more thrust there rolls left-down (negative U1) and pitches
    # nose down (negative U2 in FLU, positive x gives -k2*x).
    assert a[0, 0] < 0 and a[1, 0] < 0


@settings(max_examples=200)
@given(st.lists(st.floats(160.0**2, 490.0**2), min_size=4, max_size=4))
def test_allocation_inverse_round_trips_inside_limits(omega_sq):
    w = np.array(omega_sq)
    u = ALLOC.forward(w)
    res = ALLOC.solve(*u)
    assert np.allclose(res.omega_sq_rad2_s2, w, rtol=1e-9, atol=1e-6)
    assert not any(res.saturated)
    assert np.allclose(res.wrench, u, rtol=1e-9, atol=1e-12)


@settings(max_examples=200)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-30.0, 30.0), st.floats(0.0, 20.0))
def test_saturating_inverse_stays_within_motor_limits(u1, u2, u3, u0):
    res = ALLOC.solve(u1, u2, u3, u0)
    w = np.array(res.omega_sq_rad2_s2)
    assert np.all(w >= ALLOC.omega_sq_min - 1e-6) and np.all(w <= ALLOC.omega_sq_max + 1e-6)
    assert np.allclose(ALLOC.forward(w), res.wrench)


def test_saturation_gives_up_yaw_before_thrust_and_roll_pitch():
    hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
    u1, u2 = 0.05, -0.03
    res = ALLOC.solve(u1, u2, 40.0, hover)  # far more yaw than the motors can give
    assert any(res.saturated)
    assert res.wrench[3] == pytest.approx(hover, rel=1e-9)
    assert res.wrench[0] == pytest.approx(u1, rel=1e-9)
    assert res.wrench[1] == pytest.approx(u2, rel=1e-9)
    assert 0 < res.wrench[2] < 40.0
    assert res.saturated_axes == (False, False, True, False)


def test_a_deliverable_wrench_saturates_no_axis():
    hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
    assert ALLOC.solve(0.05, -0.03, 0.1, hover).saturated_axes == (False,) * 4


def test_saturation_reports_motors_when_thrust_is_impossible():
    res = ALLOC.solve(0.0, 0.0, 0.0, 100.0)
    assert all(res.saturated)
    assert np.allclose(res.omega_sq_rad2_s2, ALLOC.omega_sq_max)
    assert res.saturated_axes[3]


def test_rotational_acceleration_solves_euler_equation():
    inertia = VEHICLE.inertia_kg_m2
    omega = np.array([0.4, -0.3, 1.2])
    torque = np.array([0.01, -0.02, 0.005])
    h = np.array([0.0, 0.0, 0.05])
    dw = rotational_acceleration(inertia, omega, torque, h)
    lhs = inertia @ dw + np.cross(omega, inertia @ omega) + np.cross(omega, h)
    assert np.allclose(lhs, torque, atol=1e-12)


@given(angles, angles, st.floats(-3.1, 3.1), st.floats(-8, 8), st.floats(-8, 8), st.floats(-8, 8))
def test_state_kinematics_gives_thrust_axis_and_drag_of_the_vector_functions(
    phi, theta, psi, vx, vy, vz
):
    eta = np.array([phi, theta, psi])
    vel = np.array([vx, vy, vz])
    state = VehicleState(0.5, np.array([1.0, -2.0, 3.0]), vel, eta, np.array([0.1, -0.2, 0.3]))
    drag = (0.12, 0.15, 0.3)
    kin = state_kinematics(state, drag)
    assert kin[:12] == (1.0, -2.0, 3.0, vx, vy, vz, phi, theta, psi, 0.1, -0.2, 0.3)
    assert np.allclose(kin[12:16], [np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)])
    assert np.allclose(kin[16:19], thrust_direction(eta), atol=1e-12)
    assert np.allclose(kin[19:22], drag_force_nwu(np.array(drag), eta, vel), atol=1e-9)


@settings(deadline=None, max_examples=100)
@given(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.2, 1.2), st.floats(-3.0, 3.0)),
    st.tuples(*[st.floats(-3.0, 3.0)] * 3),
)
def test_plain_float_kinematics_are_the_euler_rate_matrix(euler, deta):
    phi, theta, _ = euler
    trig = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta))
    omega = body_rates(trig, deta)
    assert np.allclose(omega, euler_rate_matrix(np.array(euler)) @ np.array(deta), atol=1e-12)
    assert np.allclose(euler_rates(trig, omega), deta, atol=1e-9)

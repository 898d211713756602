"""The control laws' equations (9)-(14) as functions: each against its definition."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.controllers.laws import (
    MAX_TILT_RAD,
    collective_thrust,
    desired_acceleration,
    desired_euler_acceleration,
    desired_tilt,
    desired_tilt_jets,
    rotation_torque,
    rotor_force,
    state_feedback,
)
from companion.model import euler_rate_matrix, euler_rate_matrix_dot, thrust_direction
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
finite = st.floats(-5.0, 5.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)


@settings(deadline=None, max_examples=200)
@given(
    st.tuples(finite, finite, st.floats(0.5, 20.0)), vec3, vec3, st.tuples(finite, finite, finite)
)
def test_desired_tilt_is_the_value_of_the_jets(force, dforce, ddforce, psi):
    # the attitude target's fast path is pinned to the jets the inverse dynamics law flies
    phi, theta = desired_tilt_jets(force, dforce, ddforce, psi)
    assert desired_tilt(force, psi[0]) == (phi[0], theta[0])


def test_desired_tilt_points_thrust_along_the_requested_force():
    for force, psi in [((1.0, -2.0, 7.0), 0.4), ((-0.5, 0.3, 6.0), -2.0), ((0.0, 0.0, 5.0), 1.0)]:
        phi, theta = desired_tilt_jets(force, (0, 0, 0), (0, 0, 0), (psi, 0.0, 0.0))
        g = thrust_direction(np.array([phi[0], theta[0], psi]))
        assert np.allclose(g, np.array(force) / np.linalg.norm(force), atol=1e-12)


def test_desired_tilt_derivatives_match_finite_differences():
    def force(t):
        return np.array([math.sin(t), 0.5 * math.cos(2 * t), 7.0 + 0.3 * math.sin(3 * t)])

    def dforce(t):
        return np.array([math.cos(t), -math.sin(2 * t), 0.9 * math.cos(3 * t)])

    def ddforce(t):
        return np.array([-math.sin(t), -2 * math.cos(2 * t), -2.7 * math.sin(3 * t)])

    def psi(t):
        return (0.3 * math.sin(t), 0.3 * math.cos(t), -0.3 * math.sin(t))

    def jets(t):
        return desired_tilt_jets(tuple(force(t)), tuple(dforce(t)), tuple(ddforce(t)), psi(t))

    t, h = 0.7, 1e-5
    (p0, t0), (pl, tl), (ph, th) = jets(t), jets(t - h), jets(t + h)
    assert (ph[0] - pl[0]) / (2 * h) == pytest.approx(p0[1], abs=1e-7)
    assert (th[0] - tl[0]) / (2 * h) == pytest.approx(t0[1], abs=1e-7)
    assert (ph[1] - pl[1]) / (2 * h) == pytest.approx(p0[2], abs=1e-6)
    assert (th[1] - tl[1]) / (2 * h) == pytest.approx(t0[2], abs=1e-6)


def test_desired_acceleration_is_the_reference_less_the_pd_on_the_errors():
    acc = desired_acceleration(
        (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (1.5, 2.0, 2.0), (0.0, 0.0, 0.0), (0.5, -0.5, 1.0),
        (4.0, 4.0, 9.0), (2.0, 2.0, 3.0),
    )  # fmt: skip
    assert acc == (0.5 + 4.0 * 0.5 - 2.0 * 0.1, -0.5 - 2.0 * 0.2, 1.0 - 9.0 - 3.0 * 0.3)


def test_rotor_force_holds_the_weight_and_the_drag():
    assert rotor_force(2.0, (0.0, 0.0, 0.0), (0.1, -0.2, 0.3), 9.8) == (0.1, -0.2, 0.3 + 19.6)


def test_rotor_force_keeps_its_direction_within_the_largest_tilt():
    ax, ay, az = rotor_force(1.0, (30.0, -40.0, -8.8), (0.0, 0.0, 0.0), 9.8)
    assert np.isclose(np.arctan2(np.hypot(ax, ay), az), MAX_TILT_RAD)
    assert np.isclose(ay / ax, -40.0 / 30.0)
    assert rotor_force(1.0, (0.0, 0.0, -20.0), (0.0, 0.0, 0.0), 9.8)[2] > 0.0


def test_desired_euler_acceleration_wraps_the_yaw_error():
    out = desired_euler_acceleration(
        (0.0, 0.0, 3.1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-3.1, 0.0, 0.0),
        100.0, 10.0,
    )  # fmt: skip
    # the yaw error is 2 pi - 6.2 = 0.083 rad the short way, not 6.2
    assert np.isclose(out[2], -100.0 * (6.2 - 2.0 * np.pi))


def test_collective_thrust_divides_by_the_tilt_and_caps_it():
    assert collective_thrust(10.0, 1.0, 1.0) == 10.0
    assert np.isclose(
        collective_thrust(10.0, np.cos(0.3), np.cos(0.2)), 10.0 / np.cos(0.3) / np.cos(0.2)
    )
    assert np.isclose(collective_thrust(10.0, 0.0, 1.0), 10.0 / np.cos(MAX_TILT_RAD))


@settings(deadline=None, max_examples=100)
@given(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.2, 1.2), finite), vec3, vec3, finite)
def test_rotation_torque_is_eq_13_on_the_euler_rate_matrices(euler, deta, ddeta, hz):
    inertia = NOMINAL.inertia_kg_m2
    lam = euler_rate_matrix(np.array(euler))
    omega = lam @ np.array(deta)
    domega = lam @ np.array(ddeta) + euler_rate_matrix_dot(np.array(euler), np.array(deta)) @ deta
    want = inertia @ domega + np.cross(omega, inertia @ omega + np.array([0.0, 0.0, 1e-3 * hz]))
    phi, theta, _ = euler
    trig = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta))
    flat = tuple(inertia.ravel().tolist())
    got = rotation_torque(flat, trig, deta, ddeta, tuple(omega.tolist()), 1e-3 * hz)
    assert np.allclose(got, want, atol=1e-9)


def test_state_feedback_is_minus_k_times_the_error():
    rng = np.random.default_rng(0)
    k, err = rng.normal(size=(4, 12)), rng.normal(size=12)
    out = state_feedback(tuple(map(tuple, k.tolist())), tuple(err.tolist()))
    assert np.allclose(out, -k @ err, atol=1e-12)

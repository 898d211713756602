"""Full state feedback, eq (14): LQR design on the hover linearisation; the designed poles."""

import numpy as np
import pytest

from companion.controllers import make_controller
from companion.controllers.state_feedback import StateFeedbackController, linearized_hover_model
from companion.model import (
    euler_rate_matrix,
    euler_rates_from_body_rates,
    rotational_acceleration,
    thrust_direction,
)
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


def _numerical_linearisation(vehicle, eps=1e-6):
    """A, B by finite differences of eq (1) (heading psi = 0) about hover."""
    m, g, inertia = vehicle.mass_kg, vehicle.gravity_m_s2, vehicle.inertia_kg_m2

    def f(s, u):
        eta, deta = s[6:9], s[9:12]
        # body rates from Euler rates near hover: Omega = Lambda deta
        omega = euler_rate_matrix(eta) @ deta
        acc = thrust_direction(eta) * (m * g + u[3]) / m - np.array([0, 0, g])
        domega = rotational_acceleration(inertia, omega, u[:3])
        # ddeta to first order about hover equals domega
        ddeta = domega
        _ = euler_rates_from_body_rates(eta, omega)
        return np.concatenate([s[3:6], acc, deta, ddeta])

    s0, u0 = np.zeros(12), np.zeros(4)
    a = np.column_stack(
        [(f(s0 + eps * e, u0) - f(s0 - eps * e, u0)) / (2 * eps) for e in np.eye(12)]
    )
    b = np.column_stack(
        [(f(s0, u0 + eps * e) - f(s0, u0 - eps * e)) / (2 * eps) for e in np.eye(4)]
    )
    return a, b


def test_linearised_model_matches_eq1_numerically():
    a, b = linearized_hover_model(NOMINAL.mass_kg, NOMINAL.inertia_kg_m2, NOMINAL.gravity_m_s2)
    a_fd, b_fd = _numerical_linearisation(NOMINAL)
    assert np.allclose(a, a_fd, atol=1e-6)
    assert np.allclose(b, b_fd, atol=1e-6)


def test_closed_loop_has_the_designed_poles():
    ctrl = StateFeedbackController(NOMINAL)
    a_fd, b_fd = _numerical_linearisation(NOMINAL)
    poles = np.sort_complex(np.linalg.eigvals(a_fd - b_fd @ ctrl.K))
    assert np.allclose(poles, np.sort_complex(ctrl.poles), atol=1e-5)
    assert np.all(poles.real < -1.0)


def test_redesign_moves_gains_with_the_parameters():
    ctrl = StateFeedbackController(NOMINAL)
    k_before = ctrl.K.copy()
    ctrl.set_parameters(NOMINAL.mass_kg * 1.5, NOMINAL.inertia_kg_m2 * 1.5)
    heavy = NOMINAL.with_param_error(0.5)
    a, b = linearized_hover_model(heavy.mass_kg, heavy.inertia_kg_m2, heavy.gravity_m_s2)
    assert not np.allclose(ctrl.K, k_before)
    assert np.allclose(
        np.sort_complex(np.linalg.eigvals(a - b @ ctrl.K)), np.sort_complex(ctrl.poles)
    )


def test_state_feedback_hover_command_is_the_weight():
    from companion.state import VehicleState
    from companion.trajectory import Hover

    ctrl = make_controller("state-feedback", NOMINAL, adaptive=False)
    ref = Hover((0.0, 0.0, 1.0)).sample(0.0)
    out = ctrl.update(VehicleState(0.0, ref.pos_nwu_m, np.zeros(3), np.zeros(3), np.zeros(3)), ref)
    assert out.thrust_n == pytest.approx(NOMINAL.mass_kg * NOMINAL.gravity_m_s2, rel=1e-9)
    assert np.allclose(out.torque_flu_n_m, 0.0, atol=1e-12)

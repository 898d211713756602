"""Inverse dynamics, eq (9)-(13): exact tracking on its own model, tilt law, saturation."""

import dataclasses

import numpy as np
import pytest

from companion.controllers import ControllerConfigError, make_controller
from companion.controllers.inverse_dynamics import InverseDynamicsController
from companion.model import euler_rates_from_body_rates, rotational_acceleration, thrust_direction
from companion.state import VehicleState
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


OWN_MODEL_STEP_S = 4e-3
"""RK4's step on the own-model flights: its integration error over 4 s of the eight is
5e-10 m (1e-3 s: 2e-12 m), far below what the tests judge."""


def _own_model_flight(vehicle, traj, duration_s, dt_s=OWN_MODEL_STEP_S, offset_m=(0.0, 0.0, 0.0)):
    """Integrate eq (1) (RK4) with the controller evaluated at every stage."""
    ctrl = InverseDynamicsController(vehicle)
    g = vehicle.gravity_m_s2
    ref0 = traj.sample(0.0)
    x = np.concatenate(
        [
            ref0.pos_nwu_m + np.array(offset_m),
            ref0.vel_nwu_m_s,
            [0.0, 0.0, ref0.yaw_rad],
            np.zeros(3),
        ]
    )

    def rhs(t, x):
        eta, omega = x[6:9], x[9:12]
        st = VehicleState(t, x[0:3], x[3:6], eta, omega)
        out = ctrl.update(st, traj.sample(t))
        acc = thrust_direction(eta) * out.thrust_n / vehicle.mass_kg - np.array([0, 0, g])
        dw = rotational_acceleration(vehicle.inertia_kg_m2, omega, out.torque_flu_n_m)
        return np.concatenate([x[3:6], acc, euler_rates_from_body_rates(eta, omega), dw])

    err = []
    t = 0.0
    for _ in range(round(duration_s / dt_s)):
        k1 = rhs(t, x)
        k2 = rhs(t + dt_s / 2, x + dt_s / 2 * k1)
        k3 = rhs(t + dt_s / 2, x + dt_s / 2 * k2)
        k4 = rhs(t + dt_s, x + dt_s * k3)
        x = x + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt_s
        err.append(np.linalg.norm(x[0:3] - traj.sample(t).pos_nwu_m))
    return np.array(err)


def test_inverse_dynamics_tracks_exactly_on_its_own_model():
    # Drag and rotor momentum off: the own-model plant is then exactly eq (1) as inverted.
    vehicle = dataclasses.replace(
        NOMINAL, drag_coefficient_n_s2_m2=np.zeros(3), motor_inertia_kg_m2=0.0
    )
    traj = FigureEight(size_m=2.0, period_s=6.0, altitude_m=1.0, yaw_amplitude_rad=0.5)
    err = _own_model_flight(vehicle, traj, 4.0)
    assert err.max() < 1e-6


def test_inverse_dynamics_rejects_an_initial_offset_on_its_own_model():
    vehicle = dataclasses.replace(
        NOMINAL, drag_coefficient_n_s2_m2=np.zeros(3), motor_inertia_kg_m2=0.0
    )

    traj = FigureEight(size_m=2.0, period_s=6.0)
    err = _own_model_flight(vehicle, traj, 4.0, offset_m=(0.3, -0.2, 0.1))
    assert err[0] > 0.3 and err[-1] < 0.01


def test_hover_output_is_the_weight_without_saturation():
    ctrl = make_controller("inverse-dynamics", NOMINAL, adaptive=False)
    traj = FigureEight()
    ref = traj.sample(0.0)
    st = VehicleState(0.0, ref.pos_nwu_m, np.zeros(3), np.zeros(3), np.zeros(3))
    out = ctrl.update(st, ref)
    assert out.thrust_n == pytest.approx(NOMINAL.mass_kg * NOMINAL.gravity_m_s2, rel=1e-9)
    assert np.allclose(out.torque_flu_n_m, 0.0, atol=1e-9)
    assert not out.saturated.any()
    assert out.motor_thrust_n.sum() == pytest.approx(out.thrust_n, rel=1e-9)
    assert np.allclose(out.attitude_target_nwu_flu, [1, 0, 0, 0], atol=1e-12)


def test_unknown_controller_name_is_a_clear_error():
    with pytest.raises(ControllerConfigError, match="unknown controller"):
        make_controller("pid", NOMINAL, adaptive=False)

"""The vehicle file the bench writes: the user's template with the measured motors."""

import numpy as np
import pytest

from bench.fit import StepMean, fit_motor
from bench.outputs import fitted_vehicle
from companion.vehicle import family_paths, load_vehicle


def _fits(vehicle, scale):
    # Rising and falling steps of each motor's curve times ``scale``, rpm from k2.
    ups = np.arange(1100, 2001, 50, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    fits = {}
    for motor in vehicle.motors:
        steps = []
        for pwm, d in seq:
            thrust = float(motor.curve.thrust_at_pwm_n(pwm)) * scale
            omega = np.sqrt(thrust / vehicle.k2_n_s2)
            steps.append(StepMean(pwm, d, thrust, 0.0, 100, rpm=omega * 60 / (2 * np.pi),
                                  torque_n_m=thrust * vehicle.k1_n_m_s2 / vehicle.k2_n_s2))  # fmt: skip
        fits[motor.index] = fit_motor(motor.index, steps)
    return fits


def test_body_and_geometry_are_the_templates_and_the_motors_the_benchs():
    truth = load_vehicle(family_paths("x450")[0])
    template = load_vehicle(family_paths("x450")[1]).with_param_error(0.3)
    out = fitted_vehicle(template, _fits(truth, 1.0))
    assert out.mass_kg == template.mass_kg
    np.testing.assert_array_equal(out.inertia_kg_m2, template.inertia_kg_m2)
    np.testing.assert_array_equal(out.motor_positions_flu_m, template.motor_positions_flu_m)
    assert out.k2_n_s2 == pytest.approx(truth.k2_n_s2, rel=1e-3)
    assert out.k1_n_m_s2 == pytest.approx(truth.k1_n_m_s2, rel=1e-3)
    assert (out.omega_min_rad_s, out.omega_max_rad_s) == (
        template.omega_min_rad_s,
        template.omega_max_rad_s,
    )
    for got, want in zip(out.motors, truth.motors, strict=True):
        assert got.curve.thrust_at_pwm_n(1500.0) == pytest.approx(
            want.curve.thrust_at_pwm_n(1500.0), rel=1e-3
        )

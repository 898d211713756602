"""The vehicle file the bench writes: the user's template with the measured motors."""

from dataclasses import replace

import numpy as np
import pytest

from bench.fit import StepMean, fit_motor
from bench.outputs import fitted_vehicle
from companion.vehicle import family_paths, load_vehicle, save_vehicle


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


def test_a_measured_k1_is_written_with_its_standard_deviation(tmp_path):
    truth = load_vehicle(family_paths("x450")[0])
    template = load_vehicle(family_paths("x450")[1])
    assert template.k1_std_pct is None
    out = fitted_vehicle(template, _fits(truth, 1.0))
    # noise-free steps: the fits' errors are at rounding level, far below a percent
    assert out.k1_std_pct is not None and 0.0 <= out.k1_std_pct < 0.01
    save_vehicle(out, tmp_path / "v.toml")
    assert load_vehicle(tmp_path / "v.toml").k1_std_pct == pytest.approx(out.k1_std_pct)


def test_without_a_torque_sensor_k1_stays_the_templates_and_unmeasured():
    truth = load_vehicle(family_paths("x450")[0])
    template = load_vehicle(family_paths("x450")[1])
    fits = {m: replace(f, torque_ratio_m=None) for m, f in _fits(truth, 1.0).items()}
    out = fitted_vehicle(template, fits)
    assert out.k1_n_m_s2 == template.k1_n_m_s2
    assert out.k1_std_pct is None

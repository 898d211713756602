"""The vehicle value type: hover allocation, parameter-error beliefs."""

import numpy as np
import pytest

from companion.vehicle import (
    VehicleFileError,
    default_nominal_path,
    default_truth_path,
    load_vehicle,
)


def test_default_curve_gives_hover_near_340_rad_s():
    v = load_vehicle(default_truth_path())
    hover_thrust_n = v.mass_kg * v.gravity_m_s2 / 4
    assert np.sqrt(hover_thrust_n / v.k2_n_s2) == pytest.approx(340, abs=5)
    pwm = v.motors[0].curve.pwm_for_thrust_us(hover_thrust_n)
    assert v.motors[0].curve.thrust_at_pwm_n(pwm) == pytest.approx(hover_thrust_n)


def test_param_error_targets_one_parameter():
    nominal = load_vehicle(default_nominal_path())
    v = nominal.with_param_error(0.2, "Ix")
    assert v.inertia_kg_m2[0, 0] == pytest.approx(1.2 * nominal.inertia_kg_m2[0, 0])
    assert v.mass_kg == nominal.mass_kg and v.inertia_kg_m2[2, 2] == nominal.inertia_kg_m2[2, 2]
    products = nominal.with_param_error(-0.5, "products").inertia_kg_m2
    assert products[0, 1] == pytest.approx(0.5 * nominal.inertia_kg_m2[0, 1])
    assert products[1, 1] == nominal.inertia_kg_m2[1, 1]
    with pytest.raises(VehicleFileError, match="param_error_target"):
        nominal.with_param_error(0.1, "Ixx")


def test_a_derived_body_keeps_the_invariants_of_a_loaded_one():
    vehicle = load_vehicle(default_truth_path())
    skew = np.array(vehicle.inertia_kg_m2, dtype=float)
    skew[0, 1] += 1e-3
    with pytest.raises(VehicleFileError, match=r"body\.inertia_kg_m2: must be symmetric"):
        vehicle.with_body(vehicle.mass_kg, skew)
    with pytest.raises(VehicleFileError, match=r"body\.mass_kg"):
        vehicle.with_body(0.0, vehicle.inertia_kg_m2)

"""Reported motor outputs to rotor speeds and the wrench of eq (2), on the nominal file."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.identification import IdentifierConfig
from companion.model import allocation_matrix
from companion.motor_output_model import (
    RAD_S_PER_RPM,
    MotorOutputError,
    MotorOutputModel,
    identifier_for_motor_outputs,
)
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
MODEL = MotorOutputModel(NOMINAL)
LO, HI = NOMINAL.omega_min_rad_s, NOMINAL.omega_max_rad_s
# speeds whose thrust every motor's curve covers
CURVE_LO = max(LO, *(math.sqrt(m.curve.thrust_n[0] / NOMINAL.k2_n_s2) for m in NOMINAL.motors))
CURVE_HI = min(HI, *(math.sqrt(m.curve.thrust_n[-1] / NOMINAL.k2_n_s2) for m in NOMINAL.motors))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(CURVE_LO * 1.01, CURVE_HI * 0.99), min_size=4, max_size=4))
def test_pwm_of_a_rotor_speed_through_the_curves_gives_the_speed_back(omega):
    pwm = [
        float(m.curve.pwm_for_thrust_us(NOMINAL.k2_n_s2 * w * w))
        for m, w in zip(NOMINAL.motors, omega, strict=True)
    ]
    assert MODEL.omega_from_pwm(pwm) == pytest.approx(omega, rel=1e-9)


def test_pwm_below_the_curve_settles_at_the_minimum_speed_and_rpm_converts():
    floor = [max(LO, math.sqrt(m.curve.thrust_n[0] / NOMINAL.k2_n_s2)) for m in NOMINAL.motors]
    assert MODEL.omega_from_pwm([0.0] * 4) == pytest.approx(floor)
    assert MODEL.omega_from_rpm([6000, 0, -60, 60]) == pytest.approx(
        [6000 * RAD_S_PER_RPM, 0.0, 60 * RAD_S_PER_RPM, 60 * RAD_S_PER_RPM]
    )
    with pytest.raises(MotorOutputError):
        MODEL.omega_from_pwm([1500.0, math.nan, 1500.0, 1500.0])
    with pytest.raises(MotorOutputError):
        MODEL.omega("dshot", [1, 2, 3, 4])


def test_wrench_is_eq_2_of_the_nominal_file():
    omega = np.array([610.0, 640.0, 600.0, 655.0])
    assert MODEL.wrench(omega.tolist()) == pytest.approx(allocation_matrix(NOMINAL) @ omega**2)


def test_measured_speeds_switch_the_lag_model_off_and_commanded_ones_keep_it():
    base = IdentifierConfig(mass_only=True)
    assert identifier_for_motor_outputs(base, "rpm").command_lag_s == 0.0
    assert identifier_for_motor_outputs(base, "rpm").mass_only is False
    assert not identifier_for_motor_outputs(base, "rpm").identify_thrust_mismatch
    pwm = identifier_for_motor_outputs(base, "pwm")
    assert pwm.command_lag_s is None and pwm.identify_thrust_mismatch and not pwm.mass_only

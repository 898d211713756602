"""The identifier, eq (15)-(19): recovery from rigid-body data, wind-up, physical guards, and
the actuation parameters on a realistic airframe (the RLS step, the regressors and the
settings have their own test modules)."""

import math
from dataclasses import replace

import numpy as np
import pytest
from airframes import realistic_airframe, with_com_error, with_curve_scales, write_pair
from rigid_body import WRENCH_GIVEN, rigid_body_samples, rotorless

from companion.identification import (
    ACTUATION_NAMES,
    PAPER_P0,
    Identifier,
    IdentifierConfig,
    inertia_from_phi,
    is_physical_inertia,
    phi_from_parameters,
)
from companion.state import VehicleState
from companion.vehicle import FAMILY, default_nominal_path, family_paths, load_vehicle
from sitl.harness import FlightConfig, run_flight

NOMINAL = load_vehicle(default_nominal_path())
PHI_TRUE = phi_from_parameters(NOMINAL.mass_kg, NOMINAL.inertia_kg_m2)


def _rigid_body_flight(duration_s, reported_torque_scale=1.0, wrong_torque_s=0.0, flagged=True):
    """Exact Euler equations and translation under a known multi-sine wrench (no noise).

    The identifier is told ``reported_torque_scale`` times the torque applied (-1: data
    that imply a negative, non-physical inertia); for the first ``wrong_torque_s`` a torque
    half the applied one, said to be unknown when ``flagged``."""
    ident = Identifier(rotorless(NOMINAL.with_param_error(0.3)), WRENCH_GIVEN)
    for state, torque, thrust in rigid_body_samples(NOMINAL, duration_s):
        wrong = state.t_s < wrong_torque_s
        told = (0.5 if wrong else reported_torque_scale) * torque
        ident.update(state, told, thrust, np.zeros(4), rotation_known=not (wrong and flagged))
    return ident


def test_identifier_recovers_inertia_and_mass_from_exact_rigid_body_data():
    ident = _rigid_body_flight(12.0)
    est = ident.estimate()
    assert est.healthy
    assert est.mass_kg == pytest.approx(NOMINAL.mass_kg, rel=1e-3)
    assert np.linalg.norm(est.inertia_kg_m2 - NOMINAL.inertia_kg_m2) < 0.01 * np.linalg.norm(
        NOMINAL.inertia_kg_m2
    )


@pytest.mark.slow
def test_periods_with_unknown_torques_feed_the_mass_and_not_the_inertia():
    unknown = _rigid_body_flight(12.0, wrong_torque_s=3.0)
    taken = _rigid_body_flight(12.0, wrong_torque_s=3.0, flagged=False)
    est = unknown.estimate()
    assert est.mass_kg == pytest.approx(NOMINAL.mass_kg, rel=1e-3)
    assert unknown.mass_samples == taken.mass_samples  # the mass rows take every period
    error = np.linalg.norm(est.inertia_kg_m2 - NOMINAL.inertia_kg_m2)
    assert error < 0.01 * np.linalg.norm(NOMINAL.inertia_kg_m2)
    # the same torques taken as known leave their bias in the inertia
    biased = np.linalg.norm(taken.estimate().inertia_kg_m2 - NOMINAL.inertia_kg_m2)
    assert biased > 5 * error


def test_the_running_mass_is_found_before_the_first_iteration_with_its_confidence():
    # a belief 30 % heavy; the first RLS iteration closes at warmup_s + update_period_s
    ident = Identifier(rotorless(NOMINAL.with_param_error(0.3)), WRENCH_GIVEN)
    first_iteration_s = WRENCH_GIVEN.warmup_s + WRENCH_GIVEN.update_period_s
    stds = []
    for state, torque, thrust in rigid_body_samples(NOMINAL, first_iteration_s - 0.1):
        assert not ident.update(state, torque, thrust, np.zeros(4))
        # the running pass keeps the confidence the accessor computes afresh
        assert ident.mass_std_now == ident.mass_relative_std()
        stds.append(ident.mass_std_now)
    assert ident.iterations == 0
    assert ident.mass_kg == pytest.approx(NOMINAL.mass_kg, rel=1e-3)
    assert math.isinf(stds[0]) and 0.0 < stds[-1] < 1e-3
    assert ident.relative_std()[6] == ident.mass_std_now


def test_rejected_iteration_leaves_neither_its_estimate_nor_its_information():
    # one window of data implying -I: non-physical, rejected; restoring only the estimate
    # would keep the window's information and pin the estimate at the nominal
    ident = _rigid_body_flight(0.6, reported_torque_scale=-1.0)
    assert ident.iterations == 1 and ident.rejected == 1 and ident.healthy
    nominal = NOMINAL.with_param_error(0.3)
    # the rotation block: the inertia, then the actuation parameters (none yet identified)
    n_rot = 6 + len(ACTUATION_NAMES)
    assert np.array_equal(ident.rotation.phi, np.r_[PHI_TRUE[:6] * 1.3, np.zeros(n_rot - 6)])
    assert np.allclose(ident.phi[:6], phi_from_parameters(1.0, nominal.inertia_kg_m2)[:6])
    assert np.array_equal(ident.rotation.P, PAPER_P0 * np.eye(n_rot))
    assert ident.rotation.updates == 0


def test_ten_minute_hover_without_excitation_keeps_p_and_phi_bounded():
    rng = np.random.default_rng(7)
    nominal = NOMINAL.with_param_error(0.2)
    ident = Identifier(nominal)
    rate_hz = 50.0
    weight = NOMINAL.mass_kg * NOMINAL.gravity_m_s2
    hover_omega = np.full(4, np.sqrt(weight / 4 / NOMINAL.k2_n_s2))
    for k in range(round(600.0 * rate_hz)):
        st = VehicleState(
            k / rate_hz,
            1e-3 * rng.normal(size=3),
            1e-2 * rng.normal(size=3),
            2e-3 * rng.normal(size=3),
            2e-3 * rng.normal(size=3),
        )
        ident.update(st, 1e-4 * rng.normal(size=3), weight + 0.01 * rng.normal(), hover_omega)
    est = ident.estimate()
    p = est.covariance
    assert np.all(np.isfinite(p)) and np.trace(p) <= 7 * 1e5 * (1 + 1e-9)
    assert est.healthy
    assert is_physical_inertia(est.inertia_kg_m2)
    assert np.all(np.abs(est.inertia_kg_m2) < 4 * np.abs(nominal.inertia_kg_m2).max())
    # the excited mass is found; the unexcited inertia stays where it was believed
    assert est.mass_kg == pytest.approx(NOMINAL.mass_kg, rel=0.02)
    assert np.allclose(est.inertia_kg_m2, nominal.inertia_kg_m2, rtol=0.5, atol=5e-4)


def test_non_physical_estimates_are_rejected():
    ident = Identifier(
        NOMINAL, IdentifierConfig(max_rejections=2, command_lag_s=0.0, update_period_s=0.1)
    )
    for k in range(200):
        st = VehicleState(k * 0.004, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
        ident.update(st, np.zeros(3), -5.0, np.zeros(4))  # a "negative weight"
        assert ident.estimate().mass_kg == NOMINAL.mass_kg
    est = ident.estimate()
    assert ident.rejected == 2
    assert not est.healthy and "non-physical" in ident.reason
    assert inertia_from_phi(ident.phi).shape == (3, 3)


def test_non_finite_state_marks_identifier_unhealthy():
    ident = Identifier(NOMINAL)
    st = VehicleState(0.0, np.zeros(3), np.array([np.nan, 0, 0]), np.zeros(3), np.zeros(3))
    ident.update(st, np.zeros(3), 6.8, np.zeros(4))
    ident.update(
        VehicleState(0.01, np.zeros(3), np.array([np.nan, 0, 0]), np.zeros(3), np.zeros(3)),
        np.zeros(3),
        6.8,
        np.zeros(4),
    )
    assert not ident.estimate().healthy


# ---------------------------------------------------------------- a realistic airframe
# Closed-loop flights of the first figure-eight (hover start, belief 30 % wrong) on the
# realistic airframe of tests/airframes.py; the nominal differs from the truth as a bench
# would leave it.

FIRST_EIGHT_S = 9.1
"""Ramp 1 s, hold 0.1 s, one 8 s eight."""
TARGET_PRINCIPAL_PCT = 0.5
TARGET_NORM_PCT = 2.0
TARGET_MASS_PCT = 0.5


def _fly_realistic(tmp_path, nominal, identifier=None, turbulence="none", seed=0):
    truth_path, nominal_path = write_pair(tmp_path, REALISTIC, nominal)
    cfg = FlightConfig(
        truth_path=truth_path, nominal_path=nominal_path, param_error=0.3,
        duration_s=FIRST_EIGHT_S, turbulence=turbulence, seed=seed, identifier=identifier,
    )  # fmt: skip
    return run_flight(cfg).summary


def test_mass_rows_wait_for_the_lag_model_to_take_the_rotors_speeds():
    # airborne at the true hover on a belief 30 % heavy: the first command is 14 % faster
    # than the rotors, which the lag model takes at it; the x650's motors lag by 55 ms, and
    # mass rows from 0.02 s on took the first rows' thrust up to a fifth high: 0.57 % on the
    # mass after 1.5 s of still air with exact sensors
    truth_path, nominal_path = family_paths("x650")
    cfg = FlightConfig(
        truth_path=str(truth_path), nominal_path=str(nominal_path), param_error=0.3,
        duration_s=1.5, sensor_noise=False,
    )  # fmt: skip
    s = run_flight(cfg).summary
    # fed from the second period on (the first has no applied command yet)
    first_s = 1.0 / cfg.control_rate_hz
    lag_s = load_vehicle(nominal_path).time_constant_s
    assert s["identification_start_s"] == pytest.approx(first_s + IdentifierConfig().warmup_s)
    assert s["mass_rows_start_s"] == pytest.approx(first_s + 3 * lag_s)
    assert s["identification_error_pct"]["mass"] < 0.1


def test_the_mass_rows_warm_up_leaves_the_rotation_rows_as_they_were():
    truth = load_vehicle(family_paths("x450")[0])
    early, late = (
        Identifier(truth, replace(WRENCH_GIVEN, command_lag_s=0.04, mass_warmup_s=w))
        for w in (WRENCH_GIVEN.warmup_s, 0.3)
    )
    for state, torque, thrust in rigid_body_samples(rotorless(truth), 2.0):
        omega = [math.sqrt(thrust / (4 * truth.k2_n_s2))] * 4
        for ident in (early, late):
            ident.update(state, torque, thrust, omega)
    assert np.array_equal(early.rotation.phi, late.rotation.phi)
    assert late.mass_kg != early.mass_kg  # the mass rows themselves did change


REALISTIC = realistic_airframe()
PAPER_SEVEN = IdentifierConfig(
    identify_com_offset=False, identify_yaw_coefficient=False, identify_thrust_mismatch=False
)
"""The paper's seven parameters only."""


def _fly_first_eight(truth_path, nominal_path, **flight):
    """One eight flown from a belief 30 % wrong; the flight's summary."""
    cfg = FlightConfig(
        truth_path=str(truth_path), nominal_path=str(nominal_path), param_error=0.3,
        duration_s=FIRST_EIGHT_S, **flight,
    )  # fmt: skip
    return run_flight(cfg).summary


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", FAMILY)
def test_identifier_recovers_inertia_within_half_percent_on_each_family_member(vehicle):
    s = _fly_first_eight(*family_paths(vehicle), turbulence="light", seed=1)
    err = s["identification_error_pct"]
    assert s["healthy"]
    assert err["principal_max"] <= TARGET_PRINCIPAL_PCT
    assert err["tensor_norm"] <= TARGET_NORM_PCT


@pytest.mark.slow
@pytest.mark.parametrize("seed", [4, 7])
def test_hover_start_keeps_the_rotors_start_out_of_the_inertia(seed):
    # x650 taken over hovering: its rotors spin at the truth's hover speeds and the lag model
    # starts at the first command of a belief 30 % wrong (seed 4: rotation rows taken while
    # the two converged put Iz 0.54 % off); the rotor momentum the vehicle had at the start
    # was taken as a reaction torque impulse (seed 7: Iz 0.54 % off)
    s = _fly_first_eight(*family_paths("x650"), turbulence="light", seed=seed, start="hover")
    assert s["healthy"]
    assert s["identification_error_pct"]["principal_max"] <= TARGET_PRINCIPAL_PCT


@pytest.mark.slow
def test_a_com_offset_of_the_belief_leaves_the_inertia_unbiased(tmp_path):
    # x650 believed with its CoM 8 mm forward of the truth's, taken over hovering, exact
    # sensors: the belief's first commands are off the rotors' speeds motor by motor (the
    # allocation about the wrong point), a roll/pitch transient the first window took for
    # inertia before the rotation rows waited for the lag model (Iy 0.99 % off)
    truth = load_vehicle(family_paths("x650")[0])
    offset = (0.008, 0.0, 0.0)
    truth_path, nominal_path = write_pair(tmp_path, truth, with_com_error(truth, offset))
    s = _fly_first_eight(truth_path, nominal_path, sensor_noise=False, start="hover")
    assert s["identification_error_pct"]["principal_max"] <= TARGET_PRINCIPAL_PCT
    assert np.allclose(s["identified"]["com_offset_xy_flu_m"], offset[:2], atol=1e-4)


@pytest.mark.slow
def test_take_off_keeps_the_first_moments_on_the_wrong_belief_out_of_the_inertia():
    # racer5: rotation rows from the flight law's first moments (the jitter of loop gains
    # made for a belief 30 % wrong, the gyro's noise in both) put k1 5 % and Iz 1.7 % off
    s = _fly_first_eight(*family_paths("racer5"), turbulence="light", seed=5, start="takeoff")
    assert s["healthy"]
    assert s["identification_error_pct"]["principal_max"] <= TARGET_PRINCIPAL_PCT


@pytest.mark.slow
def test_the_mass_weighs_every_row_alike_so_a_late_downdraft_stays_under_the_target():
    # the paper's vehicle from the ground, light turbulence, seed 3: downdrafts of 1-1.7 m/s
    # late in the eight, whose drag the identifier cannot model (it does not know the wind)
    # and which looks like extra weight; with the paper's forgetting on the mass those rows
    # weighed up to 2.4 times the first ones and the mass ended 0.52 % off, with every row
    # alike 0.44 %
    s = _fly_first_eight(*family_paths("paper"), turbulence="light", seed=3, start="takeoff")
    assert s["healthy"]
    assert s["identification_error_pct"]["mass"] <= 0.9 * TARGET_MASS_PCT


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_identifier_recovers_inertia_within_half_percent_on_realistic_airframe(tmp_path, seed):
    s = _fly_realistic(tmp_path, REALISTIC, turbulence="light", seed=seed)
    err = s["identification_error_pct"]
    assert s["healthy"]
    assert err["principal_max"] <= TARGET_PRINCIPAL_PCT
    assert err["tensor_norm"] <= TARGET_NORM_PCT


@pytest.mark.slow
def test_curve_error_on_one_motor_no_longer_biases_the_principal_moments(tmp_path):
    # motor 1 believed 0.4 % stronger than it is: less than a bench fit leaves
    nominal = with_curve_scales(REALISTIC, (1.004, 1.0, 1.0, 1.0))
    err = _fly_realistic(tmp_path, nominal)["identification_error_pct"]
    assert err["principal_max"] <= TARGET_PRINCIPAL_PCT and err["tensor_norm"] <= TARGET_NORM_PCT
    # the paper's seven parameters fit the motor's error as inertia
    seven = _fly_realistic(tmp_path, nominal, PAPER_SEVEN)["identification_error_pct"]
    assert seven["principal_max"] > 2 * TARGET_PRINCIPAL_PCT


@pytest.mark.slow
def test_identifier_finds_the_com_offset_and_the_yaw_coefficient(tmp_path):
    # the CoM 3 mm forward and 2 mm right of where it is believed, k1 believed 5 % low
    offset = (0.003, -0.002, 0.0)
    nominal = replace(with_com_error(REALISTIC, offset), k1_n_m_s2=0.95 * REALISTIC.k1_n_m_s2)
    s = _fly_realistic(tmp_path, nominal)
    err = s["identification_error_pct"]
    assert err["principal_max"] <= TARGET_PRINCIPAL_PCT and err["tensor_norm"] <= TARGET_NORM_PCT
    ident = s["identified"]
    assert np.allclose(ident["com_offset_xy_flu_m"], offset[:2], atol=1e-4)
    assert ident["k1_n_m_s2"] == pytest.approx(REALISTIC.k1_n_m_s2, rel=0.01)
    seven = _fly_realistic(tmp_path, nominal, PAPER_SEVEN)["identification_error_pct"]
    assert seven["principal_max"] > 2 * TARGET_PRINCIPAL_PCT


@pytest.mark.slow
def test_a_common_thrust_error_scales_mass_and_inertia_alike(tmp_path):
    # every curve believed 1 % weaker than it is: the motors give 1/0.99 of the thrust and
    # torque believed, and c T = M (a + g) cannot tell c from M, nor c U_rot from I
    s = _fly_realistic(tmp_path, with_curve_scales(REALISTIC, (0.99,) * 4))
    ident = s["identified"]
    mass_ratio = ident["mass_kg"] / REALISTIC.mass_kg
    moments = np.diag(ident["inertia_kg_m2"]) / np.diag(REALISTIC.inertia_kg_m2)
    assert mass_ratio == pytest.approx(0.99, abs=0.002)
    assert np.allclose(moments, 0.99, atol=0.004)


def test_provisional_inertia_anticipates_the_iteration_and_changes_nothing():
    ident = Identifier(rotorless(NOMINAL.with_param_error(0.3)), WRENCH_GIVEN)
    assert ident.provisional_inertia() is None  # no data yet
    provisional = None
    for state, torque, thrust in rigid_body_samples(NOMINAL, 1.1):
        iterations = ident.iterations
        ident.update(state, torque, thrust, np.zeros(4))
        if ident.iterations == 2:
            break
        if ident.iterations == iterations:
            before = ident.rotation.phi.copy(), ident.rotation.P.copy()
            provisional = ident.provisional_inertia()
            # a look at the open window: the identifier's state is left as it was
            assert np.array_equal(ident.rotation.phi, before[0])
            assert np.array_equal(ident.rotation.P, before[1])
    assert ident.iterations == 2
    # the second window's estimate, one period before its end, is the iteration's
    inertia, rel = provisional
    identified = ident.estimate().inertia_kg_m2
    assert np.linalg.norm(inertia - identified) < 2e-3 * np.linalg.norm(identified)
    assert rel.shape == (6,) and np.all(np.isfinite(rel)) and np.all(rel > 0.0)

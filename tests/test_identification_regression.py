"""The per-period regression of eq (15): the sample's two sides, the rows it adds to the
window, the periods it refuses, and the rotation rows' wait after unknown torques."""

import math

import numpy as np
import pytest
from rigid_body import WRENCH_GIVEN, rigid_body_samples, rotorless

from companion.identification.regression import (
    ROTATION_SETTLE_FILTER_TAUS,
    NonFiniteStateError,
    Regression,
    regression_sample,
)
from companion.model import state_kinematics
from companion.state import VehicleState
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
BODY = rotorless(NOMINAL)


def _state_floats(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    rates, vel = rng.normal(size=3), rng.normal(size=3)
    axis, drag = rng.normal(size=3), rng.normal(size=3)
    return rates, vel, axis, drag


def _laid_out(rates, vel, axis, drag) -> tuple[float, ...]:
    p, q, r = rates
    return (p, q, r, p * q, p * r, q * r, p * p, q * q, r * r, *vel, *axis, *drag)


def test_the_sample_is_both_sides_of_eq_15_over_the_period():
    rng = np.random.default_rng(3)
    start, end = _state_floats(rng), _state_floats(rng)
    wrench = (6.9, 0.01, -0.02, 0.003, 0.004, 0.0035, 1e5, 1.1e5, 0.9e5, 1.05e5)
    u0, torque, hz = wrench[0], np.array(wrench[1:4]), wrench[4]
    offsets = tuple(rng.normal(size=7).tolist())
    sample = regression_sample(_laid_out(*start), _laid_out(*end), wrench, offsets)
    rates, vel, axis, drag = (0.5 * (a + b) for a, b in zip(start, end, strict=True))
    assert len(sample) == 25
    np.testing.assert_allclose(sample[0:3], rates - np.array(offsets[0:3]), rtol=1e-12)
    a, b = start[0], end[0]
    products = [0.5 * (a[i] * a[j] + b[i] * b[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    products += [0.5 * (a[i] ** 2 + b[i] ** 2) for i in range(3)]
    np.testing.assert_allclose(sample[3:9], products, rtol=1e-12)
    # rotation: U - Omega x h, the rotors' momentum h along body z
    np.testing.assert_allclose(sample[9:12], torque - np.cross(rates, [0, 0, hz]), rtol=1e-12)
    assert sample[12] == pytest.approx(hz - offsets[6], rel=1e-12)
    # translation: the velocity (its derivative is the filter's), G(eta) U0 - F_res, and 1
    np.testing.assert_allclose(sample[13:16], vel - np.array(offsets[3:6]), rtol=1e-12)
    np.testing.assert_allclose(sample[16:19], axis * u0 - drag, rtol=1e-12)
    assert sample[19:21] == [1.0, u0]
    assert sample[21:25] == list(wrench[6:10])


def _regression(config=WRENCH_GIVEN) -> Regression:
    return Regression(BODY, config)


def _kin(state: VehicleState) -> tuple[float, ...]:
    return state_kinematics(state, (0.0, 0.0, 0.0))


def test_exact_rigid_body_periods_give_the_mass_from_the_windows_normal_equations():
    reg = _regression()
    entered = 0
    for state, torque, thrust in rigid_body_samples(NOMINAL, 2.0):
        entered += reg.add_period(state.t_s, _kin(state), torque, thrust, [0.0] * 4, True)
    window = reg.window
    assert entered == reg.mass_samples == window.periods > 0
    # the least-squares mass of the rows: eq (15)'s translational part holds on them
    assert window.gu / window.gg == pytest.approx(NOMINAL.mass_kg, rel=1e-4)
    # the rotation rows start at once here (no lag model, rotation_start_s 0)
    assert window.rotation_normal_equations()[:6, :6].trace() > 0.0


def test_a_period_that_does_not_advance_the_clock_enters_nothing():
    reg = _regression()
    samples = list(rigid_body_samples(NOMINAL, 0.2))
    for state, torque, thrust in samples:
        reg.add_period(state.t_s, _kin(state), torque, thrust, [0.0] * 4, True)
    before = (reg.mass_samples, reg.window.gg, reg.window.periods)
    state, torque, thrust = samples[-1]
    assert not reg.add_period(state.t_s, _kin(state), torque, thrust, [0.0] * 4, True)
    assert (reg.mass_samples, reg.window.gg, reg.window.periods) == before


def test_a_state_that_is_not_finite_is_refused_with_its_error():
    reg = _regression()
    state, torque, thrust = next(rigid_body_samples(NOMINAL, 0.1))
    with pytest.raises(NonFiniteStateError, match="non-finite state"):
        reg.add_period(state.t_s, None, torque, thrust, [0.0] * 4, True)
    bad = list(_kin(state))
    bad[9] = math.nan  # p
    with pytest.raises(NonFiniteStateError):
        reg.add_period(state.t_s + 0.004, tuple(bad), torque, thrust, [0.0] * 4, True)


def test_rotation_rows_wait_for_the_filter_after_a_period_of_unknown_torques():
    reg = _regression()
    known_until_s = 0.5
    wait_s = ROTATION_SETTLE_FILTER_TAUS / reg.filter.wf
    periods_with_z = []
    for state, torque, thrust in rigid_body_samples(NOMINAL, 1.5):
        known = abs(state.t_s - known_until_s) > 1e-6
        pending = len(reg.window.zs)
        reg.add_period(state.t_s, _kin(state), torque, thrust, [0.0] * 4, known)
        if len(reg.window.zs) != pending:
            periods_with_z.append(state.t_s)
    gap = [t for t in periods_with_z if known_until_s - 1e-6 <= t < known_until_s + wait_s]
    assert gap == []
    assert any(t < known_until_s for t in periods_with_z)
    assert any(t >= known_until_s + wait_s for t in periods_with_z)

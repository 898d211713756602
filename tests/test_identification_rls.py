"""Recursive least squares, eq (16)-(18): recovery from synthetic data, the paper's gain form,
revert, and the scalar mass block."""

import numpy as np
import pytest

from companion.identification import RecursiveLeastSquares, phi_from_parameters
from companion.identification.rls import ScalarRLS, normal_residual, scalar_normal_residual
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
PHI_TRUE = phi_from_parameters(NOMINAL.mass_kg, NOMINAL.inertia_kg_m2)


def _synthetic_rls(noise, steps=400, seed=1):
    rng = np.random.default_rng(seed)
    rls = RecursiveLeastSquares(np.zeros(7))  # paper: lambda 0.95, P0 1e5 E, Phi0 = 0
    for _ in range(steps):
        gamma = rng.normal(size=(4, 7))
        u = gamma @ PHI_TRUE + noise * rng.normal(size=4)
        rls.update(gamma, u)
    return rls


def test_rls_recovers_known_phi_from_noise_free_data_to_1e_6():
    rls = _synthetic_rls(0.0)
    assert np.max(np.abs(rls.phi - PHI_TRUE)) < 1e-6


def test_rls_degrades_gracefully_with_noise():
    errors = [np.max(np.abs(_synthetic_rls(n).phi - PHI_TRUE)) for n in (1e-5, 1e-4, 1e-3)]
    assert errors[0] < 1e-4
    # roughly proportional to the noise, never blowing up
    assert errors[0] < errors[1] < errors[2] < 1e-2
    assert errors[2] / errors[1] == pytest.approx(10.0, rel=0.6)


def test_rls_revert_restores_the_state_before_the_last_normal_step():
    rng = np.random.default_rng(2)
    rls = RecursiveLeastSquares(np.zeros(6), 0.95, 1e3)
    gamma = rng.normal(size=(9, 6))
    rls.update_normal(gamma.T @ gamma, gamma.T @ (gamma @ np.ones(6)))
    phi, p = rls.phi.copy(), rls.P.copy()
    rls.update_normal(gamma.T @ gamma, gamma.T @ (gamma @ -np.ones(6)))
    assert rls.revert()
    assert np.array_equal(rls.phi, phi) and np.array_equal(rls.P, p) and rls.updates == 1
    assert not rls.revert()  # one step back only
    # the next step goes on from the restored information
    again = RecursiveLeastSquares(np.zeros(6), 0.95, 1e3)
    again.update_normal(gamma.T @ gamma, gamma.T @ (gamma @ np.ones(6)))
    for r in (rls, again):
        r.update_normal(gamma.T @ gamma, gamma.T @ (gamma @ np.full(6, 2.0)))
    assert np.allclose(rls.phi, again.phi, rtol=1e-12) and np.allclose(rls.P, again.P, rtol=1e-12)
    # a dead-zoned step has nothing to undo (the step before it stays)
    rls.min_excitation = 1e9
    assert not rls.update_normal(gamma.T @ gamma, gamma.T @ (gamma @ np.ones(6)))
    assert not rls.revert()


def _paper_step(phi, p, gamma, u, lam):
    """Eq (16)-(18) as the paper prints them (the gain form)."""
    gain = p @ gamma.T @ np.linalg.inv(lam * np.eye(len(u)) + gamma @ p @ gamma.T)
    return phi + gain @ (u - gamma @ phi), (p - gain @ gamma @ p) / lam


def test_rls_step_is_eq_16_to_18_as_printed():
    rng = np.random.default_rng(7)
    gamma = rng.normal(size=(9, 6))
    u = gamma @ np.arange(1.0, 7.0) + 0.01 * rng.normal(size=9)
    rls = RecursiveLeastSquares(np.zeros(6), 0.95, 1e3, trace_max=1e9)
    phi, p = np.zeros(6), 1e3 * np.eye(6)
    for _ in range(3):
        assert rls.update(gamma, u)
        phi, p = _paper_step(phi, p, gamma, u, 0.95)
    assert np.allclose(rls.phi, phi, rtol=1e-9, atol=1e-12)
    # the gain form loses digits to cancellation (P0 = 1e3 against entries of 1e-5)
    assert np.allclose(rls.P, p, rtol=1e-6, atol=1e-8)


def test_scalar_mass_step_is_the_rls_step_of_one_parameter():
    rng = np.random.default_rng(4)
    scalar = ScalarRLS(0.5, 0.95, 10.0, 0.0)
    rls = RecursiveLeastSquares(np.array([0.5]), 0.95, 10.0)
    for k in range(30):
        g = rng.normal(size=3) * (1e-3 if k % 7 == 3 else 1.0)  # some steps hit the P bound
        u = 0.7 * g + 0.01 * rng.normal(size=3)
        gg, gu, uu = float(g @ g), float(g @ u), float(u @ u)
        assert scalar.update_normal(gg, gu, uu) == rls.update_normal(np.array([[gg]]), [gu])
        assert scalar.phi == pytest.approx(float(rls.phi[0]), rel=1e-12)
        assert pytest.approx(float(rls.P[0, 0]), rel=1e-12) == scalar.P


def test_scalar_peek_is_the_iteration_it_would_make_without_applying_it():
    # the running mass asks peek_normal every control period; above the trace floor it is
    # exactly the iteration update_normal then makes
    rng = np.random.default_rng(5)
    scalar = ScalarRLS(0.5, 0.95, 10.0, 0.0)
    for _ in range(20):
        g = rng.normal(size=3)
        u = 0.7 * g + 0.01 * rng.normal(size=3)
        gg, gu, uu = float(g @ g), float(g @ u), float(u @ u)
        before = (scalar.phi, scalar.info)
        info, phi = scalar.peek_normal(gg, gu)
        assert (scalar.phi, scalar.info) == before
        assert scalar.update_normal(gg, gu, uu)
        assert (info, phi) == (scalar.info, scalar.phi)


def test_the_residual_of_normal_equations_is_the_rows_residual():
    rng = np.random.default_rng(8)
    gamma = rng.normal(size=(30, 5))
    u = gamma @ rng.normal(size=5) + 0.1 * rng.normal(size=30)
    phi = rng.normal(size=5)
    rows = np.column_stack([gamma, u])
    expected = float(np.sum((u - gamma @ phi) ** 2))
    assert normal_residual(rows.T @ rows, phi) == pytest.approx(expected, rel=1e-10)
    g, v = gamma[:, 0], u
    scalar = scalar_normal_residual(float(g @ g), float(g @ v), float(v @ v), 0.3)
    assert scalar == pytest.approx(float(np.sum((v - 0.3 * g) ** 2)), rel=1e-10)
    # an exact fit: rounding may leave a tiny negative sum, floored at 0
    exact = np.column_stack([gamma, gamma @ phi])
    assert normal_residual(exact.T @ exact, phi) >= 0.0


def test_the_mass_blocks_information_never_falls_below_its_floor():
    # what the running mass relies on: peek_normal's information is always positive
    rng = np.random.default_rng(9)
    scalar = ScalarRLS(0.5, 0.5, 10.0, 0.0)
    for k in range(200):
        gg = 0.0 if k % 3 else float(rng.uniform(0.0, 1e-3))
        scalar.update_normal(gg, 0.7 * gg, 0.5 * gg)
        assert scalar.info >= 1.0 / 10.0
        assert scalar.peek_normal(0.0, 0.0)[0] > 0.0

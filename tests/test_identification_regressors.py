"""The regressors of eq (15), rotation and translation, and the physical test of an inertia."""

import numpy as np

from companion.identification import is_physical_inertia, phi_from_parameters, rotation_regressor
from companion.identification.regressors import (
    RowMapGram,
    rotation_row_map,
    rotation_rows,
    translation_regressor,
)
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
PHI_TRUE = phi_from_parameters(NOMINAL.mass_kg, NOMINAL.inertia_kg_m2)


def test_rotation_regressor_is_eulers_equation():
    rng = np.random.default_rng(3)
    inertia = NOMINAL.inertia_kg_m2
    for _ in range(20):
        w, dw = rng.normal(size=3), rng.normal(size=3)
        prods = np.array([w[0] * w[1], w[0] * w[2], w[1] * w[2], w[0] ** 2, w[1] ** 2, w[2] ** 2])
        lhs = inertia @ dw + np.cross(w, inertia @ w)
        assert np.allclose(rotation_regressor(dw, prods) @ PHI_TRUE[:6], lhs, atol=1e-15)


def test_translation_regressor_is_newtons_equation_along_the_thrust():
    # M (dv + g e_z) = G(eta) U0 - F_res for a body of mass M, thrust U0 along the axis
    rng = np.random.default_rng(4)
    mass, g = NOMINAL.mass_kg, NOMINAL.gravity_m_s2
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        thrust, drag = rng.uniform(1.0, 20.0), rng.normal(size=3)
        dv = (thrust * axis - drag) / mass - np.array([0.0, 0.0, g])
        gamma = np.array(translation_regressor(*dv, 1.0, g))
        np.testing.assert_allclose(gamma * mass, thrust * axis - drag, rtol=1e-12, atol=1e-12)
    # the constant 1 filtered alike: g e_z scales with it
    assert translation_regressor(0.1, 0.2, 0.3, 0.5, g) == (0.1, 0.2, 0.3 + 0.5 * g)


def test_physical_inertia_check():
    assert is_physical_inertia(NOMINAL.inertia_kg_m2)
    assert not is_physical_inertia(np.diag([0.01, 0.01, 0.03]))  # triangle inequality
    assert not is_physical_inertia(np.diag([0.01, -0.01, 0.015]))
    assert not is_physical_inertia(np.array([[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.015]]))


def test_row_map_gram_equals_einsum_bit_for_bit():
    rng = np.random.default_rng(5)
    symmetric = (0.1, -0.1, 0.1, -0.1, 0.1, 0.1, -0.1, -0.1, 0.02, -0.02, 0.02, -0.02, 1e-5)
    for alloc_flat in (tuple(rng.normal(size=13).tolist()), symmetric):
        row_map = rotation_row_map(alloc_flat)
        gram = RowMapGram(row_map)
        for _ in range(200):
            z = rng.normal(size=(int(rng.integers(1, 60)), 18)) * rng.uniform(1e-4, 1e4, size=18)
            s = z.T @ z
            assert np.array_equal(gram(s), np.einsum("rij,jk,rlk->il", row_map, s, row_map))


def test_row_map_gram_leaves_a_non_finite_window_to_einsum():
    row_map = rotation_row_map(tuple(np.random.default_rng(6).normal(size=13).tolist()))
    s = np.eye(18)
    s[3, 4] = np.inf
    expected = np.einsum("rij,jk,rlk->il", row_map, s, row_map)
    assert np.array_equal(RowMapGram(row_map)(s), expected, equal_nan=True)
    assert np.isnan(expected).any()


def test_the_row_map_gives_the_rows_of_rotation_rows_for_any_period():
    # the identifier flies eq (15) through this map (sum z z^T per window, then the rows'
    # normal equations): it holds because rotation_rows is linear in z
    rng = np.random.default_rng(7)
    alloc_flat = tuple(rng.normal(size=13).tolist())
    row_map = rotation_row_map(alloc_flat)
    for _ in range(50):
        z = tuple((rng.normal(size=18) * rng.uniform(1e-3, 1e3, size=18)).tolist())
        rows = np.array(rotation_rows(z, alloc_flat)).reshape(3, 14)
        np.testing.assert_allclose(row_map @ np.array(z), rows, rtol=1e-12, atol=1e-9)

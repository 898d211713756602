"""The RLS window's normal equations: the mass block's sums are G^T G, G^T U, U^T U of its
translational rows, the rotation block's the rows of rotation_rows through the row map."""

import numpy as np

from companion.identification.regressors import RowMapGram, rotation_row_map, rotation_rows
from companion.identification.window import Z_CHUNK_FLOATS, RegressionWindow

ALLOC_FLAT = tuple(np.random.default_rng(11).normal(size=13).tolist())


def _window() -> RegressionWindow:
    return RegressionWindow(RowMapGram(rotation_row_map(ALLOC_FLAT)))


def test_the_mass_sums_are_the_normal_equations_of_the_stacked_rows():
    rng = np.random.default_rng(1)
    window = _window()
    gamma, u = rng.normal(size=(40, 3)), rng.normal(size=(40, 3)) * 9.8
    for g, f in zip(gamma.tolist(), u.tolist(), strict=True):
        window.add_mass_rows(*g, *f)
    column, rhs = gamma.reshape(-1), u.reshape(-1)  # one parameter: rows x, y, z per period
    np.testing.assert_allclose(
        (window.gg, window.gu, window.uu), (column @ column, column @ rhs, rhs @ rhs), rtol=1e-12
    )


def test_a_row_left_out_as_a_zero_row_adds_exactly_nothing():
    window = _window()
    window.add_mass_rows(0.0, 0.0, 1.5, 0.0, 0.0, -3.0)
    window.add_mass_rows(0.0, 0.0, 0.25, 0.0, 0.0, 7.0)
    assert (window.gg, window.gu, window.uu) == (
        1.5 * 1.5 + 0.25 * 0.25,
        1.5 * -3.0 + 0.25 * 7.0,
        3.0 * 3.0 + 7.0 * 7.0,
    )


def test_the_rotation_sums_give_the_normal_equations_of_rotation_rows_across_folds():
    # more periods than one fold holds: the pending ones and the folded ones both count
    rng = np.random.default_rng(2)
    window = _window()
    n_periods = Z_CHUNK_FLOATS // 18 * 2 + 7
    rows = []
    for _ in range(n_periods):
        z = (rng.normal(size=18) * rng.uniform(1e-3, 1e2, size=18)).tolist()
        window.zs += z
        if len(window.zs) >= Z_CHUNK_FLOATS:
            window.fold()
        rows.append(np.array(rotation_rows(tuple(z), ALLOC_FLAT)).reshape(3, 14))
    stacked = np.concatenate(rows)
    expected = stacked.T @ stacked
    scale = np.abs(expected).max()
    np.testing.assert_allclose(window.rotation_normal_equations(), expected, atol=1e-9 * scale)


def test_reset_mass_keeps_the_rotation_sums_and_reset_empties_the_window():
    window = _window()
    window.add_mass_rows(1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    window.zs += [1.0] * 18
    window.periods = 1
    before = window.rotation_normal_equations().copy()
    window.reset_mass()
    assert (window.gg, window.gu, window.uu) == (0.0, 0.0, 0.0)
    assert np.array_equal(window.rotation_normal_equations(), before) and before.any()
    window.reset()
    assert window.periods == 0 and window.zs == []
    assert not window.rotation_normal_equations().any()

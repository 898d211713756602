import numpy as np
import pytest

from companion.evaluation import identification_errors_pct


def test_identification_error_is_relative_per_kind_in_percent():
    truth = np.array([[0.01, -0.001, 0.0002], [-0.001, 0.02, 0.0], [0.0002, 0.0, 0.03]])
    ident = truth.copy()
    ident[1, 1] *= 1.02
    ident[0, 1] = ident[1, 0] = -0.0011
    err = identification_errors_pct(0.707, ident, 0.7, truth)
    assert err["mass"] == pytest.approx(1.0)
    assert err["principal_max"] == pytest.approx(2.0)
    assert err["product_max"] == pytest.approx(10.0)
    assert err["tensor_norm"] == pytest.approx(
        100 * np.linalg.norm(ident - truth) / np.linalg.norm(truth)
    )


def test_zero_products_of_inertia_in_the_truth_are_skipped():
    truth = np.diag([0.01, 0.02, 0.03])
    err = identification_errors_pct(0.7, truth + 1e-4, 0.7, truth)
    assert err["product_max"] == 0.0
    assert err["principal_max"] == pytest.approx(1.0)

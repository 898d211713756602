"""The rotation regressor of eq (15) and the physical test of an inertia."""

import numpy as np

from companion.identification import is_physical_inertia, phi_from_parameters, rotation_regressor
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


def test_physical_inertia_check():
    assert is_physical_inertia(NOMINAL.inertia_kg_m2)
    assert not is_physical_inertia(np.diag([0.01, 0.01, 0.03]))  # triangle inequality
    assert not is_physical_inertia(np.diag([0.01, -0.01, 0.015]))
    assert not is_physical_inertia(np.array([[0.01, 0.02, 0], [0.02, 0.01, 0], [0, 0, 0.015]]))

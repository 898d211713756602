"""Phi and the regressors of eq (15): the inertia tensor of Phi, the physical test of an
inertia, the translational regressor of the mass, and the rotation rows linear in the inertia
and the actuation parameters (the regression is described in
:mod:`companion.identification`)."""

from __future__ import annotations

import numpy as np

PARAMETER_NAMES = ("Ix", "Ixy", "Ixz", "Iy", "Iyz", "Iz", "M")
ACTUATION_NAMES = (
    "com_x_m", "com_y_m", "yaw_per_thrust_m", "k1_error",
    "thrust_error_1", "thrust_error_2", "thrust_error_3",
)  # fmt: skip
"""The rotation block's parameters beyond the inertia (see :mod:`companion.identification`): the CoM's
offset from the nominal one (x, y body FLU, m), a yaw torque proportional to the thrust
(N m per N), the relative error of the nominal yaw coefficient k1, and the relative thrust
errors of motors 1-3 about the motors' mean (motor 4's is minus their sum)."""
_COLS_COM = (6, 7, 8)
_COLS_K1 = (9,)
_COLS_THRUST = (10, 11, 12)
_N_ROT_COLS = 6 + len(ACTUATION_NAMES)
ROTATION_Z_PER_PERIOD = 18
"""Filtered quantities per control period the rotation rows are linear in (see
:func:`rotation_rows`)."""


def inertia_from_phi(phi: np.ndarray) -> np.ndarray:
    """The 3x3 symmetric inertia tensor of Phi's first six entries."""
    ix, ixy, ixz, iy, iyz, iz = (float(v) for v in phi[:6])
    return np.array([[ix, ixy, ixz], [ixy, iy, iyz], [ixz, iyz, iz]])


def phi_from_parameters(mass_kg: float, inertia_kg_m2: np.ndarray) -> np.ndarray:
    """Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M)."""
    i = np.asarray(inertia_kg_m2, dtype=float)
    return np.array([i[0, 0], i[0, 1], i[0, 2], i[1, 1], i[1, 2], i[2, 2], float(mass_kg)])


def is_physical_inertia(inertia_kg_m2: np.ndarray) -> bool:
    """Positive definite and the principal moments obey the triangle inequality.

    The second moment of the mass distribution, S = tr(I)/2 E - I, must be positive
    semi-definite for a real body; that is the triangle inequality. Both checks use
    principal minors in plain floats (cheaper than an eigen-decomposition).
    """
    (a, b, c), (_, d, e), (_, _, f) = np.asarray(inertia_kg_m2, dtype=float).tolist()
    return _is_physical_entries(a, b, c, d, e, f)


def _is_physical_entries(a: float, b: float, c: float, d: float, e: float, f: float) -> bool:
    """:func:`is_physical_inertia` on (Ix, Ixy, Ixz, Iy, Iyz, Iz) as plain floats."""
    if not (a > 0.0 and a * d - b * b > 0.0):
        return False
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    if det <= 0.0:
        return False
    h = 0.5 * (a + d + f)
    sa, sd, sf = h - a, h - d, h - f
    tol = -1e-12 * h * h
    if min(sa, sd, sf) < -1e-12 * h:
        return False
    if sa * sd - b * b < tol or sa * sf - c * c < tol or sd * sf - e * e < tol:
        return False
    det_s = sa * (sd * sf - e * e) - b * (b * sf - e * c) + c * (b * e - sd * c)
    return det_s >= tol * h


def rotation_regressor(rate_dot_flu: np.ndarray, products: np.ndarray) -> np.ndarray:
    """Gamma_rot (3x6) of eq (15) with I dOmega + Omega x I Omega = Gamma_rot @ (Ix, Ixy,
    Ixz, Iy, Iyz, Iz).

    ``products`` is (pq, pr, qr, p^2, q^2, r^2) (filtered alike, in the identifier).
    """
    a1, a2, a3 = (float(v) for v in rate_dot_flu)
    pq, pr, qr, pp, qq, rr = (float(v) for v in products)
    return np.array(
        [
            [a1, a2 - pr, a3 + pq, -qr, qq - rr, qr],
            [pr, a1 + qr, rr - pp, a2, a3 - pq, -pr],
            [-pq, pp - qq, a1 - qr, pq, a2 + pr, a3],
        ]
    )


def translation_regressor(
    dv_x: float, dv_y: float, dv_z: float, one: float, gravity_m_s2: float
) -> tuple[float, float, float]:
    """Gamma_trans (3x1, NWU) of eq (15)'s translational part: G(eta) U0 - F_res = M (dv + g
    e_z) is U_trans = Gamma_trans M with Gamma_trans = dv + g e_z.

    In the filtered regression ``dv_*`` is the filtered acceleration s H[v] and ``one`` the
    constant 1 as the filter leaves it, H[1] (it starts from rest with the other channels,
    so that both sides of the rows hold from the first sample on).
    """
    return dv_x, dv_y, dv_z + gravity_m_s2 * one


def rotation_rows(z: tuple[float, ...], alloc_flat: tuple[float, ...]) -> tuple[float, ...]:
    """The three rotation rows [Gamma_rot | U] (14 floats each: the six inertia columns of
    :func:`rotation_regressor`, the actuation columns of ``ACTUATION_NAMES``, U) of one
    control period, from its filtered quantities ``z`` = (dp, dq, dr, pq, pr, qr, p^2, q^2,
    r^2, U1, U2, U3 of the rotors' drag, U3 net of the reaction torque, U0, omega_1^2 ..
    omega_4^2) and the nominal allocation ``alloc_flat`` (k2 y_i, -k2 x_i, -k1 s_i, k2).

    Linear in ``z``: the identifier keeps only sum(z z^T) per window and gets the rows'
    normal equations from it (through :func:`rotation_row_map`, built from this function).
    """
    t1, t2, yaw, t3, thrust, w0, w1, w2, w3 = z[9:]
    inertia_rows = rotation_regressor(z[0:3], z[3:9]).tolist()
    bx0, bx1, bx2, bx3, by0, by1, by2, by3, bz0, bz1, bz2, bz3, _ = alloc_flat
    # each motor's share of the torque commands: omega_i^2 about the motors' mean; a motor's
    # thrust error e_i adds e_i A_i d_i to the torque (A_i its column of eq 2), taken
    # relative to motor 4's (the errors sum to 0)
    mean = 0.25 * (w0 + w1 + w2 + w3)
    d0, d1, d2, d3 = w0 - mean, w1 - mean, w2 - mean, w3 - mean
    x3, y3, z3 = bx3 * d3, by3 * d3, bz3 * d3
    # the CoM offset x, y, the yaw per thrust, the k1 error, the thrust errors 1-3
    actuation = (
        (0.0, thrust, 0.0, 0.0, x3 - bx0 * d0, x3 - bx1 * d1, x3 - bx2 * d2),
        (-thrust, 0.0, 0.0, 0.0, y3 - by0 * d0, y3 - by1 * d1, y3 - by2 * d2),
        (0.0, 0.0, -thrust, -yaw, z3 - bz0 * d0, z3 - bz1 * d1, z3 - bz2 * d2),
    )
    return tuple(
        v
        for row, act, u in zip(inertia_rows, actuation, (t1, t2, t3), strict=True)
        for v in (*row, *act, u)
    )


def rotation_row_map(alloc_flat: tuple[float, ...]) -> np.ndarray:
    """:func:`rotation_rows` as a matrix L (3 x 14 x 18): row r of [Gamma_rot | U] is
    ``L[r] @ z`` (the rows are linear in ``z``), built from the function on the unit
    vectors."""
    basis = [rotation_rows(tuple(e), alloc_flat) for e in np.eye(ROTATION_Z_PER_PERIOD).tolist()]
    return np.array(basis).T.reshape(3, _N_ROT_COLS + 1, ROTATION_Z_PER_PERIOD)


class RowMapGram:
    """sum over the rows r of L_r S L_r^T for a fixed row map L (3 x n x m) and any S (m x m),
    equal bit for bit to ``np.einsum("rij,jk,rlk->il", L, S, L)`` at a fraction of its cost.

    The identifier's row map (:func:`rotation_rows` as a matrix) is mostly zeros: of einsum's
    products only about one in a hundred can be non-zero. Those are formed here as einsum
    forms them, (L[r,i,j] S[j,k]) L[r,l,k], and summed per entry (i, l) from 0.0 in einsum's
    order (j, then k, then r; ``np.bincount`` adds its weights in array order), so the
    identification's arithmetic is unchanged; a zero product added to a sum does not change
    it. A non-finite S (where 0 x inf would matter) is left to einsum.
    """

    def __init__(self, row_map: np.ndarray) -> None:
        self._row_map = np.array(row_map, dtype=float)
        _, n, m = self._row_map.shape
        self._shape = (n, n)
        # the non-zero products: pairs of non-zero entries (r, i, j), (r, i2, k) of one
        # row, in einsum's order of summation for every entry (i, i2): by j, then k, then r
        rows, cols, inner = np.nonzero(self._row_map)
        a, b = (x.ravel() for x in np.nonzero(rows[:, None] == rows[None, :]))
        r, i, j, i2, k = rows[a], cols[a], inner[a], cols[b], inner[b]
        order = np.lexsort((i2, i, r, k, j))
        r, i, j, i2, k = r[order], i[order], j[order], i2[order], k[order]
        self._cells = i * n + i2
        self._left = self._row_map[r, i, j]
        self._s_index = j * m + k
        self._right = self._row_map[r, i2, k]

    def __call__(self, s: np.ndarray) -> np.ndarray:
        if not np.isfinite(s).all():
            return np.einsum("rij,jk,rlk->il", self._row_map, s, self._row_map)
        terms = self._left * s.ravel()[self._s_index] * self._right
        sums = np.bincount(self._cells, weights=terms, minlength=self._shape[0] * self._shape[1])
        return sums.reshape(self._shape)

"""Rigid-body helpers of the simulated vehicle: principal axes, Euler's equations' constants,
attitude matrices.

Pure core: numbers in, numbers out. Quaternions are (w, x, y, z) rotating body FLU vectors
into inertial NWU. Rotation (body frame), with h = (0, 0, Im * sum(s_i * omega_i)) the rotors'
angular momentum::

    I dOmega/dt = tau - Omega x (I Omega + h) - dh/dt

The plant integrates it by RK4 in the principal axes of inertia (I = P D P^T); this module
builds the constants it needs.
"""

from __future__ import annotations

import math

import numpy as np


def principal_axes(
    inertia_kg_m2: np.ndarray,
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """I = P diag(D) P^T with P a proper rotation: (P row-major (9), (D (3), 1/D (3)))."""
    moments, axes = np.linalg.eigh(np.asarray(inertia_kg_m2, dtype=float))
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]
    p = tuple(float(v) for v in axes.ravel())
    d = (*(float(m) for m in moments), *(1.0 / float(m) for m in moments))
    return p, d


def rotation_coefficients(
    p: tuple[float, ...], d: tuple[float, ...], dt_s: float
) -> tuple[float, ...]:
    """Euler's equations in the principal axes, pre-multiplied by dt/2 for the RK4 stages.

    With K = dt/2 * dOmega'/dt per axis (Omega' the principal-axis rates, D the principal
    moments, h' = P^T (0, 0, h_z) the rotor momentum, m' = P^T tau):
    K_u = f0 m'_x + f0 (D1 - D2) v s - f0 h'_z v + f0 h'_y s, f_i = dt / (2 D_i), and
    cyclically. Returns the rows of f_i P^T (9), the three f_i (D_j - D_k), the six
    coefficients of h_z in the h' terms, and 1/3.
    """
    P0, P1, P2, P3, P4, P5, P6, P7, P8 = p
    d0, d1, d2 = d[:3]
    h2 = 0.5 * dt_s
    f0, f1, f2 = h2 / d0, h2 / d1, h2 / d2
    return (
        f0 * P0, f0 * P3, f0 * P6,
        f1 * P1, f1 * P4, f1 * P7,
        f2 * P2, f2 * P5, f2 * P8,
        f0 * (d1 - d2), f1 * (d2 - d0), f2 * (d0 - d1),
        -f0 * P8, f0 * P7,
        -f1 * P6, f1 * P8,
        -f2 * P7, f2 * P6,
        1.0 / 3.0,
    )  # fmt: skip


def level_at_yaw(quat_nwu_flu: list[float]) -> list[float]:
    """The level attitude with the yaw of ``quat_nwu_flu`` (w, x, y, z)."""
    qw, qx, qy, qz = quat_nwu_flu
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def rotation_matrix(quat_nwu_flu: list[float]) -> np.ndarray:
    """R rotating body FLU vectors into NWU for a unit quaternion (w, x, y, z)."""
    qw, qx, qy, qz = quat_nwu_flu
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )

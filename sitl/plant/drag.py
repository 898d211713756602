"""Aerodynamic drag of the simulated airframe, eq (8): quadratic per body axis.

Pure core: numbers in, numbers out. F_drag_flu = -k_res * Va * |Va| per body axis, with Va
the body-frame velocity of the vehicle relative to the air (vehicle velocity minus wind,
rotated into FLU). The plant's hot loop writes the same arithmetic out in plain floats.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def air_velocity_flu_m_s(
    rotation_nwu_flu: np.ndarray, vel_nwu_m_s: Sequence[float], wind_nwu_m_s: Sequence[float]
) -> np.ndarray:
    """Va = R^T (v - wind): the vehicle's velocity relative to the air in body FLU, m/s."""
    return rotation_nwu_flu.T @ (np.array(vel_nwu_m_s) - np.array(wind_nwu_m_s))


def drag_force_flu_n(
    air_velocity_flu_m_s: np.ndarray, drag_coefficient_n_s2_m2: Sequence[float]
) -> np.ndarray:
    """Eq (8): -k_res * Va * |Va| per body axis, N, body FLU."""
    va = air_velocity_flu_m_s
    return -np.asarray(drag_coefficient_n_s2_m2) * va * np.abs(va)

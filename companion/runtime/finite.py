"""Finite checks of the controllers' outputs and estimates (pure)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.control import (
    ControlOutput,
    ParameterEstimate,
)


def _total(values: Any) -> float:
    """Sum of an array's (or a sequence's) elements.

    On plain floats: for the handful of elements of a control output, numpy's reduction
    costs several times more than converting to a list and summing that.
    """
    if isinstance(values, np.ndarray):
        return float(sum(values.ravel().tolist() if values.ndim > 1 else values.tolist()))
    return float(np.sum(values))


def estimate_is_finite(est: ParameterEstimate) -> bool:
    """Mass, inertia and (when present) covariance are finite numbers."""
    # A sum is NaN or infinite as soon as one term is (or when finite terms overflow, which
    # no physical estimate does): one check per array instead of one per element.
    total = est.mass_kg + _total(est.inertia_kg_m2)
    if est.covariance is not None:
        total += _total(est.covariance)
    return math.isfinite(total)


def output_is_finite(out: ControlOutput) -> bool:
    """Every number of a control output is finite."""
    # A sum is NaN or infinite as soon as one term is: one check instead of five.
    total = (
        out.thrust_n
        + _total(out.motor_thrust_n)
        + _total(out.torque_flu_n_m)
        + _total(out.attitude_target_nwu_flu)
        + _total(out.rate_target_flu_rad_s)
    )
    return math.isfinite(total)

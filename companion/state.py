"""The estimated vehicle state that every controller consumes, in the paper's frames.

A value type: a ``__slots__`` dataclass, built once per control period and never changed
after (nothing assigns to its fields); plain slots rather than ``frozen=True`` because a
frozen dataclass's per-field ``object.__setattr__`` costs several times its construction on
this hot path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class VehicleState:
    """What the companion knows of the vehicle at time ``t_s``.

    Attributes:
        t_s: the vehicle's clock, seconds since boot.
        pos_nwu_m: centre of mass position, inertial NWU.
        vel_nwu_m_s: centre of mass velocity, inertial NWU.
        euler_rad: (phi, theta, psi) of body FLU relative to NWU, ZYX order.
        rate_flu_rad_s: body angular velocity Omega, FLU.
    """

    t_s: float
    pos_nwu_m: np.ndarray
    vel_nwu_m_s: np.ndarray
    euler_rad: np.ndarray
    rate_flu_rad_s: np.ndarray

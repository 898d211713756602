"""References the runtime flies besides the trajectory (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from companion.control import (
    TrajectoryPoint,
)
from companion.runtime.config import RuntimeConfigError


@dataclass(frozen=True)
class Brake:
    """From a moving reference point to rest in ``duration_s`` (quintic per axis and yaw).

    It starts at the point's position, velocity and acceleration and ends at rest where a
    constant deceleration would stop, ``pos + vel * duration / 2``. Time is local.
    """

    start: TrajectoryPoint
    duration_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise RuntimeConfigError(f"Brake.duration_s must be > 0, got {self.duration_s}")

    @property
    def end_pos_nwu_m(self) -> np.ndarray:
        """Where it stops."""
        return self.start.pos_nwu_m + 0.5 * self.duration_s * self.start.vel_nwu_m_s

    @property
    def end_yaw_rad(self) -> float:
        """The heading it stops at."""
        return self.start.yaw_rad + 0.5 * self.duration_s * self.start.yaw_rate_rad_s

    def _coefficients(self, p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray):
        T = self.duration_s
        d = p1 - p0
        c3 = (20 * d - 12 * v0 * T - 3 * a0 * T**2) / (2 * T**3)
        c4 = (-30 * d + 16 * v0 * T + 3 * a0 * T**2) / (2 * T**4)
        c5 = (12 * d - 6 * v0 * T - a0 * T**2) / (2 * T**5)
        return p0, v0, a0 / 2, c3, c4, c5

    @cached_property
    def _polynomial(self) -> tuple[np.ndarray, ...]:
        # Computed once per brake, not once per control tick.
        s = self.start
        p0 = np.append(s.pos_nwu_m, s.yaw_rad)
        v0 = np.append(s.vel_nwu_m_s, s.yaw_rate_rad_s)
        a0 = np.append(s.acc_nwu_m_s2, s.yaw_acc_rad_s2)
        p1 = np.append(self.end_pos_nwu_m, self.end_yaw_rad)
        return self._coefficients(p0, v0, a0, p1)

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference ``t_s`` seconds after braking began (at rest after the end)."""
        t = min(max(t_s, 0.0), self.duration_s)
        c0, c1, c2, c3, c4, c5 = self._polynomial
        pos = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
        acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
        jerk = 6 * c3 + t * (24 * c4 + t * 60 * c5)
        snap = 24 * c4 + t * 120 * c5
        if t_s >= self.duration_s:
            vel = np.zeros(4)
            acc = np.zeros(4)
            jerk = np.zeros(4)
            snap = np.zeros(4)
        return TrajectoryPoint(
            t_s=t_s,
            pos_nwu_m=pos[:3],
            vel_nwu_m_s=vel[:3],
            acc_nwu_m_s2=acc[:3],
            jerk_nwu_m_s3=jerk[:3],
            snap_nwu_m_s4=snap[:3],
            yaw_rad=float(pos[3]),
            yaw_rate_rad_s=float(vel[3]),
            yaw_acc_rad_s2=float(acc[3]),
        )


def position_errors_m(state_pos_nwu_m: np.ndarray, ref_pos_nwu_m: np.ndarray) -> np.ndarray:
    """Euclidean distance between rows of positions (n, 3) and references (n, 3)."""
    diff = np.asarray(state_pos_nwu_m, dtype=float) - np.asarray(ref_pos_nwu_m, dtype=float)
    return np.linalg.norm(diff.reshape(-1, 3), axis=1)

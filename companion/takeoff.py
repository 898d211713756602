"""The take-off: from where the vehicle rests to the trajectory's start, as a pure reference.

``companion fly`` and the in-process harness (``sitl fly --start takeoff``) take off the same
way: a smooth climb (:class:`~companion.trajectory.Transition`) from the resting point to the
trajectory's first point, turning to its heading, then a short settle there. The vehicle
leaves the ground on the nominal non-adaptive controller, so no ground contact force reaches
the identifier; once :meth:`Takeoff.lifted` (``LIFTOFF_HEIGHT_M`` above the resting point)
the flight law takes the climb over and identifies during it, as the paper does ("the
identification ... is made when the robot is take-off"), so the trajectory starts on
identified parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control import TrajectoryPoint, wrap_angle_rad
from companion.trajectory import Transition, transition_duration_s

LIFTOFF_HEIGHT_M = 0.2
"""Height above the take-off point from which the flight law (and identification) takes over."""
TAKEOFF_SPEED_M_S = 0.8
"""Peak climb speed, m/s."""
TAKEOFF_MIN_S = 2.0
"""Shortest climb, s."""
SETTLE_S = 1.0
"""Hold at the trajectory's start after the climb, s."""


@dataclass(frozen=True)
class Takeoff:
    """The climb and settle of one take-off (build it with :meth:`plan`).

    Attributes:
        climb: resting point to the trajectory's start, heading turned the short way.
        settle_s: hold at the start after the climb, s.
        ground_pos_nwu_m: where the vehicle rested, NWU, m.
        yaw_shift_rad: what the trajectory's heading is shifted by so that the turn is the
            short way (a multiple of 2 pi; add it to every trajectory yaw).
    """

    climb: Transition
    settle_s: float
    ground_pos_nwu_m: tuple[float, float, float]
    yaw_shift_rad: float

    @classmethod
    def plan(
        cls,
        ground_pos_nwu_m: np.ndarray,
        ground_yaw_rad: float,
        start: TrajectoryPoint,
        speed_m_s: float = TAKEOFF_SPEED_M_S,
        min_s: float = TAKEOFF_MIN_S,
        settle_s: float = SETTLE_S,
    ) -> Takeoff:
        """The take-off from rest at ``ground_pos_nwu_m`` / ``ground_yaw_rad`` to ``start``
        (the trajectory's first point), peak speed at most ``speed_m_s``."""
        gx, gy, gz = (float(v) for v in ground_pos_nwu_m)
        ground = (gx, gy, gz)
        yaw1 = ground_yaw_rad + wrap_angle_rad(start.yaw_rad - ground_yaw_rad)
        dist = float(np.linalg.norm(np.asarray(start.pos_nwu_m) - np.asarray(ground)))
        duration = transition_duration_s(dist, speed_m_s, min_s)
        climb = Transition(ground, tuple(start.pos_nwu_m), duration, ground_yaw_rad, yaw1)
        return cls(climb, float(settle_s), ground, yaw1 - start.yaw_rad)

    @property
    def duration_s(self) -> float:
        """Climb plus settle, s."""
        return self.climb.duration_s + self.settle_s

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference ``t_s`` seconds after the take-off began (the end point once over)."""
        return self.climb.sample(min(t_s, self.climb.duration_s))

    def lifted(self, pos_nwu_m: np.ndarray) -> bool:
        """Clear of the ground it took off from (so no contact force reaches the identifier)."""
        return float(pos_nwu_m[2]) - self.ground_pos_nwu_m[2] > LIFTOFF_HEIGHT_M

    def flight_law_takes_over(self, t_s: float, pos_nwu_m: np.ndarray) -> bool:
        """The hand-over: True once the flight law (and identification) should fly, ``t_s``
        seconds after the take-off began with the vehicle at ``pos_nwu_m``: as soon as it is
        :meth:`lifted`, at the end of the take-off at the latest. Until then the nominal
        non-adaptive law climbs. ``companion fly`` and the in-process harness both ask this;
        once it has said True the flight law keeps flying.
        """
        return t_s >= self.duration_s or self.lifted(pos_nwu_m)

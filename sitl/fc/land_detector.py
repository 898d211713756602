"""The flight controller's land detector: in the air once the vehicle climbs away, landed
once it has been still with the collective thrust below hover for a while (as PX4's
multicopter land detector, simplified)."""

from __future__ import annotations

import math
from collections.abc import Callable

from sitl.fc.modes import LandedState

LAND_DETECT_TIME_S = 0.5
LAND_DETECT_VZ_M_S = 0.2
LAND_DETECT_VXY_M_S = 1.0
LAND_DETECT_THRUST_FRACTION = 0.8
"""Landed needs the collective thrust below this fraction of hover (the ground carries the rest)."""
TAKEOFF_DETECT_CLIMB_M = 0.15
TAKEOFF_DETECT_VZ_M_S = 0.3


class LandDetector:
    """On the ground or in the air, from the position and velocity (inertial NWU) each cycle.

    Attributes:
        state: ON_GROUND or IN_AIR.
        flew: the vehicle has been in the air since it was armed.
        ground_z: the ground's height (NWU z, m): where the vehicle rests or last landed.
        landed_at: when it last landed (s).
    """

    def __init__(self) -> None:
        self.state = LandedState.ON_GROUND
        self.flew = False
        self.ground_z = 0.0
        self.landed_at = 0.0
        self._candidate_since: float | None = None

    def rest(self) -> None:
        """On the ground now (disarmed)."""
        self.state = LandedState.ON_GROUND
        self._candidate_since = None

    def update(
        self,
        t_s: float,
        pos: list[float],
        vel: list[float],
        armed: bool,
        hover: float,
        thrust: Callable[[], float],
    ) -> bool:
        """One cycle at ``t_s``; True when it detected a landing. ``hover`` is the hover
        thrust fraction, ``thrust`` the collective thrust demanded now (asked only while
        the vehicle is still)."""
        if not armed:
            self.state = LandedState.ON_GROUND
            self.ground_z = min(self.ground_z, pos[2]) if self.flew else pos[2]
            return False
        if self.state == LandedState.ON_GROUND:
            climbed = pos[2] - self.ground_z > TAKEOFF_DETECT_CLIMB_M
            if climbed or vel[2] > TAKEOFF_DETECT_VZ_M_S:
                self.state = LandedState.IN_AIR
                self.flew = True
                self._candidate_since = None
            return False
        quiet = (
            abs(vel[2]) < LAND_DETECT_VZ_M_S
            and math.hypot(vel[0], vel[1]) < LAND_DETECT_VXY_M_S
            and thrust() < LAND_DETECT_THRUST_FRACTION * hover
        )
        if not quiet:
            self._candidate_since = None
            return False
        if self._candidate_since is None:
            self._candidate_since = t_s
        elif t_s - self._candidate_since >= LAND_DETECT_TIME_S:
            self.state = LandedState.ON_GROUND
            self.landed_at = t_s
            self.ground_z = pos[2]
            self._candidate_since = None
            return True
        return False

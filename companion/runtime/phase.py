"""Where the flight is: the phases of the flight state machine."""

from __future__ import annotations

from enum import Enum


class Phase(Enum):
    """Where the flight is."""

    CONFIGURE = "configure"
    """Before the first command; then setting the message intervals."""
    PREFLIGHT = "preflight"
    """Reading the flight stack's parameters (ArduPilot), before the message intervals."""
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    """Asking for the control mode: OFFBOARD on PX4, GUIDED on ArduCopter."""
    ARMING = "arming"
    TAKEOFF = "takeoff"
    TRAJECTORY = "trajectory"
    HOLD = "hold"
    LANDING = "landing"
    DISARMING = "disarming"
    DONE = "done"


AIRBORNE = frozenset({Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD, Phase.LANDING})

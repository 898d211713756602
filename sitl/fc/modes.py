"""The flight controller's vocabulary: PX4's modes, MAVLink's results and severities, replies.

PX4 encodes a mode as ``main << 16 | sub << 24`` in HEARTBEAT.custom_mode; :class:`FlightMode`
holds the two bytes and the named modes (:data:`POSCTL`, :data:`OFFBOARD`, :data:`TAKEOFF`,
:data:`HOLD`, :data:`LAND`) are the ones the emulation supports.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Severity(IntEnum):
    """STATUSTEXT severities (values of MAVLink's MAV_SEVERITY)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class Result(IntEnum):
    """Command outcomes (values of MAVLink's MAV_RESULT)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(IntEnum):
    """Values of MAVLink's MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MainMode(IntEnum):
    """PX4 main modes (the ``main_mode`` byte of the custom mode)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    """PX4 AUTO sub modes (the ``sub_mode`` byte of the custom mode)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


@dataclass(frozen=True, eq=False)
class FlightMode:
    """A PX4 flight mode: main mode and (for AUTO) sub mode."""

    main: int
    sub: int = 0

    def __eq__(self, other: object) -> bool:
        # the controller compares its mode with the named constants every cycle: identity
        # first (the modes it holds are those constants), then the fields
        if self is other:
            return True
        if other.__class__ is not FlightMode:
            return NotImplemented
        return self.main == other.main and self.sub == other.sub  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((self.main, self.sub))

    @property
    def custom_mode(self) -> int:
        """PX4's HEARTBEAT custom_mode: main_mode << 16 | sub_mode << 24."""
        return (self.main << 16) | (self.sub << 24)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode:
        """Inverse of :attr:`custom_mode`."""
        return cls((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @property
    def name(self) -> str:
        """PX4's name of the mode, e.g. ``AUTO.LOITER``."""
        return MODE_NAMES.get(self, f"main {self.main} sub {self.sub}")


POSCTL = FlightMode(MainMode.POSCTL)
OFFBOARD = FlightMode(MainMode.OFFBOARD)
TAKEOFF = FlightMode(MainMode.AUTO, AutoSubMode.TAKEOFF)
HOLD = FlightMode(MainMode.AUTO, AutoSubMode.LOITER)
LAND = FlightMode(MainMode.AUTO, AutoSubMode.LAND)
MODE_NAMES = {
    POSCTL: "POSCTL",
    OFFBOARD: "OFFBOARD",
    TAKEOFF: "AUTO.TAKEOFF",
    HOLD: "AUTO.LOITER",
    LAND: "AUTO.LAND",
}
SUPPORTED_MODES = frozenset(MODE_NAMES)
CANONICAL_MODES = {mode: mode for mode in MODE_NAMES}
POSITION_MODES = frozenset({POSCTL, TAKEOFF, HOLD, LAND})

FORCE_DISARM_MAGIC = 21196
"""COMPONENT_ARM_DISARM param2 that PX4 accepts as "disarm even in the air"."""


@dataclass(frozen=True)
class Reply:
    """The outcome of a command or a setpoint: a MAV_RESULT and, unless accepted, why."""

    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        """True for :attr:`Result.ACCEPTED`."""
        return self.result == Result.ACCEPTED


ACCEPTED = Reply(Result.ACCEPTED)


@dataclass(frozen=True)
class StatusEvent:
    """Something the vehicle announces (a STATUSTEXT): mode changes, failsafes, landings."""

    t_s: float
    severity: Severity
    text: str


class SetpointKind(IntEnum):
    """Which control path the newest offboard setpoint used."""

    NONE = 0
    ATTITUDE = 1
    MOTORS = 2

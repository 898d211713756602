"""Pre-flight verdicts on the flight stack's parameters (pure)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink import mavutil

mavlink = mavutil.mavlink

GUID_OPTIONS = "GUID_OPTIONS"
GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3
"""GUID_OPTIONS bit 3 (8): SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate."""
ATC_ANGLE_BOOST = "ATC_ANGLE_BOOST"
"""ArduCopter's angle boost (default 1): divides the thrust by the cosine of the tilt."""


@dataclass(frozen=True)
class ParamVerdict:
    """A pre-flight verdict on one parameter: ``ok`` False refuses the flight with
    ``message``; ``ok`` True with a message is a warning."""

    ok: bool
    message: str = ""


def param_int(value: float | None) -> int | None:
    """An integer parameter from PARAM_VALUE's float as ArduPilot sends it (a C cast of the
    value, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST); None for no or a non-finite value."""
    if value is None or not math.isfinite(value):
        return None
    return round(value)


def guid_options_verdict(value: float | None, waited_s: float) -> ParamVerdict:
    """GUID_OPTIONS must have bit 3 set, or ArduCopter flies SET_ATTITUDE_TARGET's thrust as a
    climb rate (0.5 holds the altitude) and the companion's thrust law means nothing."""
    options = param_int(value)
    if options is None:
        return ParamVerdict(
            False,
            f"no answer to PARAM_REQUEST_READ {GUID_OPTIONS} in {waited_s:g} s, so the thrust "
            f"of SET_ATTITUDE_TARGET may be taken as a climb rate; make sure {GUID_OPTIONS} "
            f"has bit 3 set (add {GUID_OPTIONS_THRUST_AS_THRUST}) and retry",
        )
    if options & GUID_OPTIONS_THRUST_AS_THRUST:
        return ParamVerdict(True)
    return ParamVerdict(
        False,
        f"{GUID_OPTIONS} is {options}: bit 3 (SetAttitudeTarget interprets Thrust As Thrust) is "
        f"clear, so ArduPilot would fly the thrust of SET_ATTITUDE_TARGET as a climb rate; "
        f"set {GUID_OPTIONS} = {options | GUID_OPTIONS_THRUST_AS_THRUST}",
    )


def angle_boost_verdict(value: float | None, waited_s: float) -> ParamVerdict:
    """ATC_ANGLE_BOOST on divides the thrust by the cosine of the tilt; the companion already
    sends the collective thrust, so a tilted vehicle would get too much (a warning only:
    the identifier absorbs part of it as mass)."""
    boost = param_int(value)
    if boost is None:
        return ParamVerdict(
            True,
            f"no answer to PARAM_REQUEST_READ {ATC_ANGLE_BOOST} in {waited_s:g} s; if angle "
            f"boost is on, set {ATC_ANGLE_BOOST} = 0",
        )
    if boost == 0:
        return ParamVerdict(True)
    return ParamVerdict(
        True,
        f"{ATC_ANGLE_BOOST} is {boost}: ArduPilot divides the collective thrust sent by the "
        f"cosine of the tilt, so tilted flight gets too much thrust; set {ATC_ANGLE_BOOST} = 0",
    )


_PARAM_VERDICTS: dict[str, Callable[[float | None, float], ParamVerdict]] = {
    GUID_OPTIONS: guid_options_verdict,
    ATC_ANGLE_BOOST: angle_boost_verdict,
}


def preflight_verdict(name: str, value: float | None, waited_s: float) -> ParamVerdict:
    """The verdict on parameter ``name`` read as ``value`` (None: no answer in ``waited_s``)."""
    judge = _PARAM_VERDICTS.get(name)
    if judge is None:
        raise KeyError(f"no pre-flight verdict for parameter {name!r}")
    return judge(value, waited_s)

"""Offboard setpoints as PX4 takes them: validated, converted to the paper's frames, or refused.

Pure: SET_ATTITUDE_TARGET (an attitude and/or body rates, a collective thrust, NED/FRD) and
HIL_ACTUATOR_CONTROLS (four normalised motor commands) in, an :class:`AttitudeSetpoint` or
the motor commands out, or the :class:`~sitl.fc.modes.Reply` that says why not.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from companion import frames
from companion.vehicle import MOTOR_COUNT
from sitl.fc.modes import Reply, Result

# SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK).
TYPEMASK_ROLL_RATE_IGNORE = 1
TYPEMASK_PITCH_RATE_IGNORE = 2
TYPEMASK_YAW_RATE_IGNORE = 4
TYPEMASK_THRUST_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128
RATE_IGNORE_BITS = (
    TYPEMASK_ROLL_RATE_IGNORE,
    TYPEMASK_PITCH_RATE_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
)

SETPOINT_TOLERANCE = 1e-4
"""How far outside 0..1 a normalised thrust or motor command may be (rounding) and be clipped."""
MOTOR_SETPOINT_LO = -SETPOINT_TOLERANCE
MOTOR_SETPOINT_HI = 1.0 + SETPOINT_TOLERANCE
QUATERNION_NORM_TOLERANCE = 0.05
"""A setpoint quaternion whose norm is further than this from 1 is rejected, not renormalised."""
MAX_SETPOINT_RATE_RAD_S = 20.0
"""Body-rate setpoints beyond this magnitude are rejected as out of range."""


class AttitudeSetpoint:
    """A valid SET_ATTITUDE_TARGET in the paper's frames.

    Attributes:
        q_nwu_flu: target attitude (w, x, y, z, unit), None for a rate setpoint.
        rate_flu_rad_s: body rates FLU (0 on the axes not given).
        rate_given: which of roll, pitch and yaw rate the frame gave.
        thrust: collective thrust, fraction 0..1 of the maximum; None when ignored.
        type_mask: the frame's ATTITUDE_TARGET_TYPEMASK bits.
    """

    __slots__ = ("q_nwu_flu", "rate_flu_rad_s", "rate_given", "thrust", "type_mask")

    def __init__(
        self,
        q_nwu_flu: tuple[float, float, float, float] | None,
        rate_flu_rad_s: tuple[float, float, float],
        rate_given: tuple[bool, bool, bool],
        thrust: float | None,
        type_mask: int,
    ) -> None:
        self.q_nwu_flu = q_nwu_flu
        self.rate_flu_rad_s = rate_flu_rad_s
        self.rate_given = rate_given
        self.thrust = thrust
        self.type_mask = type_mask


def parse_attitude_setpoint(
    q_ned_frd: Sequence[float],
    rate_frd_rad_s: Sequence[float],
    thrust: float,
    type_mask: int,
) -> AttitudeSetpoint | Reply:
    """SET_ATTITUDE_TARGET's fields checked as PX4 would use them: the setpoint, or the
    refusal (a frame that gives neither an attitude nor roll and pitch rates, a quaternion
    off unit norm, a rate beyond :data:`MAX_SETPOINT_RATE_RAD_S`, a thrust outside 0..1)."""
    type_mask = int(type_mask)
    use_att = not type_mask & TYPEMASK_ATTITUDE_IGNORE
    use_thrust = not type_mask & TYPEMASK_THRUST_IGNORE
    rate_given = tuple(not type_mask & bit for bit in RATE_IGNORE_BITS)
    if not (use_att or (rate_given[0] and rate_given[1])):
        # PX4 publishes neither an attitude nor a rate setpoint for such a frame, so it
        # does not keep OFFBOARD alive either
        return Reply(
            Result.DENIED,
            f"Setpoint rejected: type_mask {type_mask} ignores the attitude and the "
            "roll and pitch rates",
        )
    q_new = None
    if use_att:
        q = [float(v) for v in q_ned_frd]
        if not all(math.isfinite(v) for v in q):
            return Reply(Result.DENIED, "Setpoint rejected: attitude not finite")
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            return Reply(Result.DENIED, f"Setpoint rejected: quaternion norm {norm:.3g}")
        q_flu = frames.quat_ned_frd_to_nwu_flu(np.array(q) / norm).tolist()
        q_new = (q_flu[0], q_flu[1], q_flu[2], q_flu[3])
    rates = [float(v) for v in rate_frd_rad_s]
    for given, value in zip(rate_given, rates, strict=True):
        if given and not (math.isfinite(value) and abs(value) <= MAX_SETPOINT_RATE_RAD_S):
            return Reply(Result.DENIED, f"Setpoint rejected: body rate {value:.3g} rad/s")
    thrust_value = None
    if use_thrust:
        thrust_value = float(thrust)
        if not (
            math.isfinite(thrust_value)
            and -SETPOINT_TOLERANCE <= thrust_value <= 1.0 + SETPOINT_TOLERANCE
        ):
            return Reply(Result.DENIED, f"Setpoint rejected: thrust {thrust_value:.3g}")
        thrust_value = min(max(thrust_value, 0.0), 1.0)
    rates_flu = frames.frd_to_flu(
        np.array([r if g else 0.0 for r, g in zip(rates, rate_given, strict=True)])
    ).tolist()
    return AttitudeSetpoint(
        q_new if use_att else None,
        (rates_flu[0], rates_flu[1], rates_flu[2]),
        rate_given,  # type: ignore[arg-type]
        thrust_value,
        type_mask,
    )


def parse_motor_setpoint(controls: Sequence[float]) -> list[float] | Reply:
    """HIL_ACTUATOR_CONTROLS' first four controls as motor commands clipped to 0..1, or the
    refusal (fewer than four, or one outside 0..1 by more than :data:`SETPOINT_TOLERANCE`)."""
    values = [float(v) for v in controls[:MOTOR_COUNT]]
    if len(values) != MOTOR_COUNT:
        return Reply(Result.DENIED, "Setpoint rejected: need 4 motor commands")
    a, b, c, d = values
    lo, hi = MOTOR_SETPOINT_LO, MOTOR_SETPOINT_HI
    # the range test is False for NaN too, so it is the finiteness test as well
    if not (lo <= a <= hi and lo <= b <= hi and lo <= c <= hi and lo <= d <= hi):
        for v in values:
            if not lo <= v <= hi:
                return Reply(Result.DENIED, f"Setpoint rejected: motor command {v:.3g}")
    return [
        0.0 if a < 0.0 else (1.0 if a > 1.0 else a),
        0.0 if b < 0.0 else (1.0 if b > 1.0 else b),
        0.0 if c < 0.0 else (1.0 if c > 1.0 else c),
        0.0 if d < 0.0 else (1.0 if d > 1.0 else d),
    ]

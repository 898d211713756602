"""Flight-controller emulation: what a PX4 multicopter does between MAVLink and its motors.

The package: :mod:`~sitl.fc.controller` (:class:`FlightController`, the mode machine),
:mod:`~sitl.fc.output` (which loop drives the motors), :mod:`~sitl.fc.setpoints` (offboard setpoints checked and converted),
:mod:`~sitl.fc.position` (position loop), :mod:`~sitl.fc.attitude` (attitude and rate
loops), :mod:`~sitl.fc.mixer` (:class:`Allocator`), :mod:`~sitl.fc.modes` (modes, results,
replies), :mod:`~sitl.fc.land_detector` (:class:`LandDetector`) and :mod:`~sitl.fc.params`
(parameters and what PARAM_SET refuses); the public names are importable from ``sitl.fc``.

Pure core. Nothing here touches a socket or a clock: every call takes the simulated time
``t_s`` and the sensor :class:`~sitl.sensors.Measurement`, and :meth:`FlightController.update`
returns the normalised motor command (0..1, PX4 motor order) for the plant. The MAVLink
server (:mod:`sitl.server`) turns messages into these calls and the results into messages.

What it emulates (PX4 v1.14 behaviour, simplified where noted):

* Modes in PX4's custom-mode encoding (``main << 16 | sub << 24``): POSCTL (3), OFFBOARD (6),
  AUTO.TAKEOFF (4/2), AUTO.LOITER (4/3, "Hold") and AUTO.LAND (4/6). Without sticks POSCTL
  holds position like Hold.
* Arming and disarming (disarming in the air needs the force code 21196, as PX4), auto-disarm
  ``COM_DISARM_LAND`` s after a landing and ``COM_DISARM_PRFLT`` s after arming without taking
  off.
* The offboard handshake: OFFBOARD is accepted only while setpoints stream (the last two
  valid setpoints at most :data:`OFFBOARD_STREAM_MAX_GAP_S` apart and the newest no older than
  that, i.e. at least 2 Hz). Setpoints that stop for ``COM_OF_LOSS_T`` s switch the vehicle to
  Hold; after ``COM_FAIL_ACT_T`` s more of Hold in the air it lands, then disarms.
* The attitude path (SET_ATTITUDE_TARGET): PX4's quaternion attitude controller (reduced
  attitude first, yaw weighted by ``MC_YAW_WEIGHT``) feeds a PID rate controller on angular
  acceleration; the torque it asks for (``I * alpha + Omega x I Omega``) and the collective
  thrust (thrust 0..1 times the maximum collective thrust, linear in force) go through the
  inverse of eq (2) of the vehicle file, with roll/pitch kept before yaw when motors saturate,
  and each motor's thrust through the inverse of its own thrust curve to the normalised
  command.
* The motor path (HIL_ACTUATOR_CONTROLS): the four commands pass through unchanged while armed
  in OFFBOARD, for ``COM_MOT_EXP_T`` s after each frame (a few control periods; this SITL's own
  parameter, PX4 has none). A motor command that stops coming is not held open-loop for the
  whole ``COM_OF_LOSS_T``: the SITL's attitude loop holds the vehicle level at hover thrust
  until the setpoint-loss failsafe takes over.
* Only usable setpoints count for the offboard stream: a SET_ATTITUDE_TARGET must carry an
  attitude or at least roll and pitch rates (PX4's ``handle_message_set_attitude_target``
  publishes nothing else), so a frame whose type_mask ignores them is rejected.
* Failsafe parameters (:data:`FAILSAFE_PARAMS`) can be tightened but not loosened while armed,
  so no PARAM_SET can switch the setpoint-loss failsafe off in flight.
* Hold, land and take-off use the SITL's own cascaded position controller (P on position,
  PID on velocity, PX4's default gains) on top of the same attitude loop.
* A land detector like PX4's: landed when the vertical speed is small and the thrust is well
  below hover for :data:`LAND_DETECT_TIME_S`; in the air once the vehicle climbs away.

Frames: the maths is in the paper's frames (inertial NWU, body FLU, quaternions w, x, y, z
rotating body vectors into the inertial frame); setpoints arrive in MAVLink's NED/FRD and are
converted with :mod:`companion.frames`, the only module that knows the sign flips.
"""

from __future__ import annotations

from sitl.errors import FlightControllerError
from sitl.fc.attitude import (
    RATE_D,
    RATE_I,
    RATE_P,
    YAW_WEIGHT,
    AttitudeTarget,
    RateController,
    attitude_rate_setpoint,
    quat_from_thrust_yaw,
    yaw_of,
)
from sitl.fc.controller import OFFBOARD_STREAM_MAX_GAP_S, FlightController
from sitl.fc.land_detector import LAND_DETECT_TIME_S, LandDetector
from sitl.fc.mixer import Allocator
from sitl.fc.modes import (
    ACCEPTED,
    FORCE_DISARM_MAGIC,
    HOLD,
    LAND,
    MODE_NAMES,
    OFFBOARD,
    POSCTL,
    POSITION_MODES,
    SUPPORTED_MODES,
    TAKEOFF,
    AutoSubMode,
    FlightMode,
    LandedState,
    MainMode,
    Reply,
    Result,
    SetpointKind,
    Severity,
    StatusEvent,
)
from sitl.fc.params import FAILSAFE_PARAMS, PARAM_SPECS, ParamSpec
from sitl.fc.position import PositionController
from sitl.fc.setpoints import (
    MAX_SETPOINT_RATE_RAD_S,
    QUATERNION_NORM_TOLERANCE,
    SETPOINT_TOLERANCE,
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_PITCH_RATE_IGNORE,
    TYPEMASK_ROLL_RATE_IGNORE,
    TYPEMASK_THRUST_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
    AttitudeSetpoint,
    parse_attitude_setpoint,
    parse_motor_setpoint,
)

__all__ = [
    "ACCEPTED",
    "FAILSAFE_PARAMS",
    "FORCE_DISARM_MAGIC",
    "HOLD",
    "LAND",
    "LAND_DETECT_TIME_S",
    "MAX_SETPOINT_RATE_RAD_S",
    "MODE_NAMES",
    "OFFBOARD",
    "OFFBOARD_STREAM_MAX_GAP_S",
    "PARAM_SPECS",
    "POSCTL",
    "POSITION_MODES",
    "QUATERNION_NORM_TOLERANCE",
    "RATE_D",
    "RATE_I",
    "RATE_P",
    "SETPOINT_TOLERANCE",
    "SUPPORTED_MODES",
    "TAKEOFF",
    "TYPEMASK_ATTITUDE_IGNORE",
    "TYPEMASK_PITCH_RATE_IGNORE",
    "TYPEMASK_ROLL_RATE_IGNORE",
    "TYPEMASK_THRUST_IGNORE",
    "TYPEMASK_YAW_RATE_IGNORE",
    "YAW_WEIGHT",
    "Allocator",
    "AttitudeSetpoint",
    "AttitudeTarget",
    "AutoSubMode",
    "FlightController",
    "FlightControllerError",
    "FlightMode",
    "LandDetector",
    "LandedState",
    "MainMode",
    "ParamSpec",
    "PositionController",
    "RateController",
    "Reply",
    "Result",
    "SetpointKind",
    "Severity",
    "StatusEvent",
    "attitude_rate_setpoint",
    "parse_attitude_setpoint",
    "parse_motor_setpoint",
    "quat_from_thrust_yaw",
    "yaw_of",
]

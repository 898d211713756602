"""Flight-controller emulation: what a PX4 multicopter does between MAVLink and its motors.

Pure core. Nothing here touches a socket or a clock: every call takes the simulated time
``t_s`` and the sensor :class:`~sitl.sensors.Measurement`, and :meth:`FlightController.update`
returns the normalised motor command (0..1, PX4 motor order) for the plant. The MAVLink
server (``sitl/server.py``) turns messages into these calls and the results into messages.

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

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from companion import frames
from companion.control import max_collective_thrust_n
from companion.vehicle import MOTOR_COUNT, Vehicle
from sitl.errors import FlightControllerError
from sitl.sensors import FlatMeasurement

if TYPE_CHECKING:
    from sitl.sensors import Measurement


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
_CANONICAL_MODES = {mode: mode for mode in MODE_NAMES}
POSITION_MODES = frozenset({POSCTL, TAKEOFF, HOLD, LAND})

FORCE_DISARM_MAGIC = 21196
"""COMPONENT_ARM_DISARM param2 that PX4 accepts as "disarm even in the air"."""

# SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK).
TYPEMASK_ROLL_RATE_IGNORE = 1
TYPEMASK_PITCH_RATE_IGNORE = 2
TYPEMASK_YAW_RATE_IGNORE = 4
TYPEMASK_THRUST_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128
_RATE_IGNORE_BITS = (
    TYPEMASK_ROLL_RATE_IGNORE,
    TYPEMASK_PITCH_RATE_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
)

SETPOINT_TOLERANCE = 1e-4
"""How far outside 0..1 a normalised thrust or motor command may be (rounding) and be clipped."""
_MOTOR_SETPOINT_LO = -SETPOINT_TOLERANCE
_MOTOR_SETPOINT_HI = 1.0 + SETPOINT_TOLERANCE
QUATERNION_NORM_TOLERANCE = 0.05
"""A setpoint quaternion whose norm is further than this from 1 is rejected, not renormalised."""
MAX_SETPOINT_RATE_RAD_S = 20.0
"""Body-rate setpoints beyond this magnitude are rejected as out of range."""
OFFBOARD_STREAM_MAX_GAP_S = 0.5
"""OFFBOARD needs setpoints at >= 2 Hz: the last two at most this far apart, the newest too."""

LAND_DETECT_TIME_S = 0.5
LAND_DETECT_VZ_M_S = 0.2
LAND_DETECT_VXY_M_S = 1.0
LAND_DETECT_THRUST_FRACTION = 0.8
"""Landed needs the collective thrust below this fraction of hover (the ground carries the rest)."""
TAKEOFF_DETECT_CLIMB_M = 0.15
TAKEOFF_DETECT_VZ_M_S = 0.3
TAKEOFF_REACHED_M = 0.15

# PX4 multicopter position-controller defaults (MPC_*), SI.
XY_POS_P = 0.95
Z_POS_P = 1.0
XY_VEL_P = 1.8
XY_VEL_I = 0.4
XY_VEL_D = 0.2
Z_VEL_P = 4.0
Z_VEL_I = 2.0
XY_VEL_MAX_M_S = 2.0
Z_VEL_MAX_UP_M_S = 1.5
Z_VEL_MAX_DN_M_S = 1.0
TILT_MAX_RAD = math.radians(45.0)
THRUST_MIN_NORM = 0.08
THRUST_MAX_NORM = 0.95
VEL_INTEGRAL_LIMIT_M_S2 = 4.0

# The rate loop, on angular acceleration (rad/s^2 per rad/s): tuned for the 20 ms motor lag of
# a 0.7 kg quad, close-loop bandwidth about 50 rad/s on roll and pitch.
RATE_P = (38.0, 38.0, 20.0)
RATE_I = (40.0, 40.0, 20.0)
RATE_D = (0.35, 0.35, 0.0)
RATE_D_CUTOFF_HZ = 40.0
RATE_INTEGRAL_LIMIT_RAD_S2 = 30.0
YAW_WEIGHT = 0.4


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, allowed range (inclusive) and what it means."""

    default: float
    lo: float
    hi: float
    doc: str


PARAM_SPECS: dict[str, ParamSpec] = {
    "COM_OF_LOSS_T": ParamSpec(1.0, 0.1, 60.0, "s without offboard setpoints before failsafe"),
    "COM_FAIL_ACT_T": ParamSpec(5.0, 0.0, 60.0, "s of Hold after a failsafe before landing"),
    "COM_MOT_EXP_T": ParamSpec(
        0.02, 0.004, 1.0, "s a per-motor command stays applied (then level hold; SITL only)"
    ),
    "COM_DISARM_LAND": ParamSpec(2.0, -1.0, 20.0, "s landed before auto-disarm (<= 0: off)"),
    "COM_DISARM_PRFLT": ParamSpec(10.0, -1.0, 60.0, "s armed without take-off before disarm"),
    "MPC_THR_HOVER": ParamSpec(0.5, 0.05, 0.95, "normalised hover thrust (derived default)"),
    "MPC_LAND_SPEED": ParamSpec(0.7, 0.1, 3.0, "m/s descent speed in AUTO.LAND"),
    "MIS_TAKEOFF_ALT": ParamSpec(2.5, 0.5, 50.0, "m take-off altitude above the ground"),
    "MC_ROLL_P": ParamSpec(6.5, 0.0, 20.0, "1/s roll attitude gain"),
    "MC_PITCH_P": ParamSpec(6.5, 0.0, 20.0, "1/s pitch attitude gain"),
    "MC_YAW_P": ParamSpec(2.8, 0.0, 10.0, "1/s yaw attitude gain"),
    "MC_ROLLRATE_MAX": ParamSpec(220.0, 0.0, 1800.0, "deg/s roll rate limit"),
    "MC_PITCHRATE_MAX": ParamSpec(220.0, 0.0, 1800.0, "deg/s pitch rate limit"),
    "MC_YAWRATE_MAX": ParamSpec(200.0, 0.0, 1800.0, "deg/s yaw rate limit"),
}


FAILSAFE_PARAMS = frozenset({"COM_OF_LOSS_T", "COM_FAIL_ACT_T", "COM_MOT_EXP_T"})
"""Timeouts of the setpoint-loss failsafes: larger is looser, refused while armed."""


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


@dataclass(frozen=True)
class AttitudeTarget:
    """What the attitude loop tracks now (for the ATTITUDE_TARGET echo), MAVLink frames.

    Attributes:
        q_ned_frd: (w, x, y, z) target attitude of FRD in NED.
        rate_frd_rad_s: body-rate setpoint out of the attitude loop, FRD.
        thrust: collective thrust, fraction 0..1 of the maximum.
        type_mask: the setpoint's SET_ATTITUDE_TARGET type_mask (0 for internal targets).
    """

    q_ned_frd: tuple[float, float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    thrust: float
    type_mask: int


class SetpointKind(IntEnum):
    """Which control path the newest offboard setpoint used."""

    NONE = 0
    ATTITUDE = 1
    MOTORS = 2


# ---------------------------------------------------------------- quaternion helpers (floats)


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qconj(q: Sequence[float]) -> tuple[float, float, float, float]:
    return (q[0], -q[1], -q[2], -q[3])


def _body_z(q: Sequence[float]) -> tuple[float, float, float]:
    """Third column of the rotation matrix: the body z axis in the inertial frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _quat_between(u: Sequence[float], v: Sequence[float]) -> tuple[float, float, float, float]:
    """The shortest rotation taking unit vector ``u`` onto unit vector ``v``."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if dot < -1.0 + 1e-9:
        # opposite: half a turn about any axis normal to u
        ax = (0.0, -u[2], u[1]) if abs(u[0]) < 0.9 else (-u[1], u[0], 0.0)
        n = math.sqrt(ax[0] ** 2 + ax[1] ** 2 + ax[2] ** 2)
        return (0.0, ax[0] / n, ax[1] / n, ax[2] / n)
    w = 1.0 + dot
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def _quat_from_thrust_yaw(
    thrust_nwu: Sequence[float], yaw_rad: float
) -> tuple[float, float, float, float]:
    """Attitude (NWU/FLU) whose body z is along ``thrust_nwu`` and whose heading is ``yaw_rad``."""
    tn = math.sqrt(thrust_nwu[0] ** 2 + thrust_nwu[1] ** 2 + thrust_nwu[2] ** 2)
    zb = (thrust_nwu[0] / tn, thrust_nwu[1] / tn, thrust_nwu[2] / tn)
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    yb = (
        zb[1] * xc[2] - zb[2] * xc[1],
        zb[2] * xc[0] - zb[0] * xc[2],
        zb[0] * xc[1] - zb[1] * xc[0],
    )
    n = math.sqrt(yb[0] ** 2 + yb[1] ** 2 + yb[2] ** 2)
    yb = (yb[0] / n, yb[1] / n, yb[2] / n)
    xb = (
        yb[1] * zb[2] - yb[2] * zb[1],
        yb[2] * zb[0] - yb[0] * zb[2],
        yb[0] * zb[1] - yb[1] * zb[0],
    )
    rot = np.array([[xb[0], yb[0], zb[0]], [xb[1], yb[1], zb[1]], [xb[2], yb[2], zb[2]]])
    return _quat_from_rotation(rot)


def _quat_from_rotation(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _yaw_of(q: Sequence[float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def attitude_rate_setpoint(
    q: Sequence[float],
    q_sp: Sequence[float],
    gains: Sequence[float],
    yaw_weight: float = YAW_WEIGHT,
) -> tuple[float, float, float]:
    """PX4's quaternion attitude controller: body-rate setpoint (rad/s) from the attitude error.

    The tilt error is corrected first (reduced attitude) and the yaw error only with weight
    ``yaw_weight``; the yaw gain is divided by the weight so small yaw errors see ``gains[2]``.
    Frame-agnostic: ``q`` and ``q_sp`` rotate body vectors into the same inertial frame and
    the result is in that body frame (FLU with NWU quaternions).
    """
    ez = _body_z(q)
    ez_sp = _body_z(q_sp)
    q_red = _quat_between(ez, ez_sp)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        # thrust axes opposite: full attitude control gives the right combination anyway
        q_red = tuple(q_sp)
    else:
        q_red = _qmul(q_red, q)
    q_mix = _qmul(_qconj(q_red), q_sp)
    if q_mix[0] < 0.0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    mw = min(max(q_mix[0], -1.0), 1.0)
    mz = min(max(q_mix[3], -1.0), 1.0)
    q_target = _qmul(
        q_red,
        (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))),
    )
    qe = _qmul(_qconj(q), q_target)
    sign = 2.0 if qe[0] >= 0.0 else -2.0
    yaw_gain = gains[2] / yaw_weight if yaw_weight > 1e-4 else gains[2]
    return (sign * qe[1] * gains[0], sign * qe[2] * gains[1], sign * qe[3] * yaw_gain)


# ---------------------------------------------------------------- allocation


class Allocator:
    """Torque and collective thrust to per-motor normalised commands, for one vehicle file.

    Inverts eq (2) in thrust form, (U1, U2, U3, U0) = B F with F_i = k2 w_i^2 and
    B = [[y_i], [-x_i], [-s_i k1/k2], [1]], so F = B^-1 U. When a motor would leave its
    thrust range the collective is shifted first, then roll/pitch torque is scaled down, and
    yaw torque only gets the room that remains (PX4's mixer priorities without air-mode).
    """

    def __init__(self, vehicle: Vehicle) -> None:
        pos = vehicle.motor_positions_flu_m
        ratio = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
        b = np.array(
            [pos[:, 1], -pos[:, 0], -vehicle.spin_signs * ratio, np.ones(MOTOR_COUNT)], dtype=float
        )
        inv = np.linalg.inv(b)
        self.b = b
        self._cols = [tuple(float(v) for v in inv[:, j]) for j in range(4)]
        k2 = vehicle.k2_n_s2
        self.thrust_min_n = tuple(
            max(float(m.curve.thrust_n[0]), k2 * vehicle.omega_min_rad_s**2) for m in vehicle.motors
        )
        self.thrust_max_n = tuple(
            min(float(m.curve.thrust_n[-1]), k2 * vehicle.omega_max_rad_s**2)
            for m in vehicle.motors
        )
        self._tables = [
            ([float(v) for v in m.curve.thrust_n], [float(v) for v in m.curve.pwm_us])
            for m in vehicle.motors
        ]
        self._pwm_min = float(vehicle.pwm_min_us)
        self._pwm_span = float(vehicle.pwm_max_us - vehicle.pwm_min_us)

    def motor_thrusts_n(self, torque_flu_n_m: Sequence[float], thrust_n: float) -> list[float]:
        """Per-motor thrust (N) that best gives the torque (FLU, N*m) and collective thrust (N)."""
        c_roll, c_pitch, c_yaw, c_thrust = self._cols
        u1, u2, u3 = torque_flu_n_m
        lo, hi = self.thrust_min_n, self.thrust_max_n
        base = [c_thrust[i] * thrust_n for i in range(MOTOR_COUNT)]
        rp = [c_roll[i] * u1 + c_pitch[i] * u2 for i in range(MOTOR_COUNT)]
        yaw = [c_yaw[i] * u3 for i in range(MOTOR_COUNT)]

        # The largest roll/pitch share s in [0, 1] for which one common shift c fits every
        # motor: lo_i - b_i - s r_i <= hi_j - b_j - s r_j for all pairs (i, j).
        scale = 1.0
        for i in range(MOTOR_COUNT):
            for j in range(MOTOR_COUNT):
                slope = rp[j] - rp[i]
                if slope > 0.0:
                    room = (hi[j] - base[j]) - (lo[i] - base[i])
                    scale = min(scale, max(room, 0.0) / slope)
        f = [base[i] + scale * rp[i] for i in range(MOTOR_COUNT)]
        c_lo = max(lo[0] - f[0], lo[1] - f[1], lo[2] - f[2], lo[3] - f[3])
        c_hi = min(hi[0] - f[0], hi[1] - f[1], hi[2] - f[2], hi[3] - f[3])
        # shift the collective only as far as needed (towards the limits' overlap)
        shift = min(max(0.0, c_lo), c_hi) if c_lo <= c_hi else 0.5 * (c_lo + c_hi)
        f = [v + shift for v in f]
        # the largest share of the yaw torque that keeps every motor in range
        share = 1.0
        for i in range(MOTOR_COUNT):
            y = yaw[i]
            if y > 0.0 and f[i] + y > hi[i]:
                share = min(share, max(0.0, (hi[i] - f[i]) / y))
            elif y < 0.0 and f[i] + y < lo[i]:
                share = min(share, max(0.0, (lo[i] - f[i]) / y))
        return [min(max(f[i] + share * yaw[i], lo[i]), hi[i]) for i in range(MOTOR_COUNT)]

    def commands_for_thrusts(self, thrust_n: Sequence[float]) -> list[float]:
        """Normalised 0..1 commands whose steady-state thrusts are ``thrust_n`` (each curve)."""
        out = []
        for f, (thrust_tab, pwm_tab) in zip(thrust_n, self._tables, strict=True):
            pwm = _interp(thrust_tab, pwm_tab, f)
            out.append(min(max((pwm - self._pwm_min) / self._pwm_span, 0.0), 1.0))
        return out

    def thrusts_for_commands(self, command: Sequence[float]) -> list[float]:
        """Steady-state thrust (N) of each motor at normalised commands (through each curve)."""
        return [
            _interp(pwm_tab, thrust_tab, self._pwm_min + c * self._pwm_span)
            for c, (thrust_tab, pwm_tab) in zip(command, self._tables, strict=True)
        ]

    def pwm_for_commands_us(self, command: Sequence[float]) -> list[float]:
        """PWM pulse widths (us) of normalised commands."""
        return [self._pwm_min + c * self._pwm_span for c in command]


def _interp(xs: Sequence[float], ys: Sequence[float], x: float) -> float:
    """Piecewise-linear table lookup clipped to the table's ends (as numpy.interp)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, x)
    x0 = xs[i - 1]
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (xs[i] - x0)


# ---------------------------------------------------------------- the flight controller


class FlightController:
    """A PX4-like multicopter flight controller (see the module docstring).

    Args:
        vehicle: the vehicle file the autopilot is configured with (allocation, inertia for
            the rate loop, motor curves); the SITL passes the same truth file the plant flies.
        params: overrides of :data:`PARAM_SPECS` defaults (``MPC_THR_HOVER`` defaults to the
            vehicle's exact hover thrust fraction).
    """

    def __init__(self, vehicle: Vehicle, params: dict[str, float] | None = None) -> None:
        self.vehicle = vehicle
        self.allocator = Allocator(vehicle)
        self.max_thrust_n = max_collective_thrust_n(vehicle)
        self._inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self._I = tuple(float(v) for v in self._inertia.ravel())
        self.params: dict[str, float] = {name: spec.default for name, spec in PARAM_SPECS.items()}
        self.armed = False
        hover = vehicle.mass_kg * vehicle.gravity_m_s2 / self.max_thrust_n
        self.params["MPC_THR_HOVER"] = float(min(max(hover, 0.05), 0.95))
        for name, value in (params or {}).items():
            reply = self.set_param(name, value)
            if not reply.accepted:
                raise FlightControllerError(reply.reason)
        self._g = float(vehicle.gravity_m_s2)

        self.mode: FlightMode = POSCTL
        self.landed_state = LandedState.ON_GROUND
        self.events: list[StatusEvent] = []

        self._last_t: float | None = None
        self._armed_at = 0.0
        self._flew = False
        self._landed_at = 0.0
        self._land_candidate_since: float | None = None
        self._ground_z = 0.0
        self._failsafe_since: float | None = None

        self._sp_kind = SetpointKind.NONE
        self._sp_times: tuple[float, float] = (-math.inf, -math.inf)
        self._sp_q: tuple[float, float, float, float] | None = None
        self._sp_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._sp_rate_given: tuple[bool, bool, bool] = (False, False, False)
        self._sp_thrust: float | None = None
        self._sp_type_mask = 0
        self._sp_motors: list[float] = [0.0] * MOTOR_COUNT
        self._sp_motors_armed = False
        # yaw the motor path's expiry hold keeps; None while motor commands are fresh
        self._motor_hold_yaw: float | None = None

        self._capture_pending = True
        self._pos_target = [0.0, 0.0, 0.0]
        self._yaw_target = 0.0
        self._vel_int = [0.0, 0.0, 0.0]
        self._prev_vel_err: list[float] | None = None
        self._rate_int = [0.0, 0.0, 0.0]
        self._rate_d_state = [0.0, 0.0, 0.0]
        self._prev_rate: list[float] | None = None

        self.motor_command: list[float] = [0.0] * MOTOR_COUNT
        self._collective = 0.0
        # motor path: the command whose collective is not computed yet (done when read)
        self._collective_cmd: list[float] | None = None
        # None: the demand is the collective (the motor path)
        self._thrust_demand: float | None = 0.0
        self._last_motor_cmd: list[float] | None = None
        self._target_q: tuple[float, float, float, float] | None = None
        self._target_rates = (0.0, 0.0, 0.0)
        self._target_type_mask = 0

    # ------------------------------------------------------------ parameters

    def set_param(self, name: str, value: float) -> Reply:
        """Set a parameter within its range (PARAM_SET); failsafe timeouts only down while armed."""
        spec = PARAM_SPECS.get(name)
        if spec is None:
            return Reply(Result.DENIED, f"unknown parameter {name}")
        value = float(value)
        if not (math.isfinite(value) and spec.lo <= value <= spec.hi):
            return Reply(
                Result.DENIED, f"{name} must be in [{spec.lo:g}, {spec.hi:g}], got {value:g}"
            )
        if self.armed and name in FAILSAFE_PARAMS and value > self.params[name]:
            return Reply(
                Result.DENIED,
                f"{name} cannot be raised while armed ({self.params[name]:g} -> {value:g}): "
                "it would weaken a failsafe",
            )
        self.params[name] = value
        return ACCEPTED

    # ------------------------------------------------------------ status

    def _say(self, t_s: float, severity: Severity, text: str) -> None:
        self.events.append(StatusEvent(t_s, severity, text))

    def take_events(self) -> list[StatusEvent]:
        """The announcements since the last call (the shell sends them as STATUSTEXT)."""
        out, self.events = self.events, []
        return out

    @property
    def in_failsafe(self) -> bool:
        """True while a setpoint-loss failsafe (Hold, then Land) is running."""
        return self._failsafe_since is not None

    @property
    def extended_landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE's landed_state: take-off and landing phases included."""
        if self.landed_state == LandedState.IN_AIR and self.armed:
            if self.mode == LAND:
                return LandedState.LANDING
            if self.mode == TAKEOFF:
                return LandedState.TAKEOFF
        return self.landed_state

    @property
    def collective_thrust(self) -> float:
        """The collective thrust now, fraction 0..1 of the maximum (ATTITUDE_TARGET.thrust)."""
        cmd = self._collective_cmd
        if cmd is not None:
            # computed when read: the motor path changes its command every cycle, and only
            # the land detector and ATTITUDE_TARGET look at this
            self._collective = sum(self.allocator.thrusts_for_commands(cmd)) / self.max_thrust_n
            self._collective_cmd = None
        return self._collective

    @collective_thrust.setter
    def collective_thrust(self, value: float) -> None:
        self._collective = value
        self._collective_cmd = None

    @property
    def attitude_target(self) -> AttitudeTarget | None:
        """What the attitude loop tracks now, in MAVLink frames; None when it is idle."""
        if self._target_q is None:
            return None
        q = frames.quat_nwu_flu_to_ned_frd(np.array(self._target_q)).tolist()
        rates = frames.flu_to_frd(np.array(self._target_rates)).tolist()
        return AttitudeTarget(
            q_ned_frd=(q[0], q[1], q[2], q[3]),
            rate_frd_rad_s=(rates[0], rates[1], rates[2]),
            thrust=self.collective_thrust,
            type_mask=self._target_type_mask,
        )

    def offboard_stream_ok(self, t_s: float) -> bool:
        """True while setpoints stream at >= 2 Hz (what OFFBOARD needs to be accepted)."""
        newest, previous = self._sp_times
        return (
            t_s - newest <= OFFBOARD_STREAM_MAX_GAP_S
            and newest - previous <= OFFBOARD_STREAM_MAX_GAP_S
        )

    # ------------------------------------------------------------ commands

    def start_airborne(self, t_s: float) -> None:
        """Begin armed, in the air, holding position (the plant is reset hovering)."""
        self.armed = True
        self._armed_at = t_s
        self._flew = True
        self.landed_state = LandedState.IN_AIR
        self.mode = HOLD
        self._capture_pending = True

    def command_arm(self, t_s: float, arm: bool, force: bool = False) -> Reply:
        """COMPONENT_ARM_DISARM."""
        if arm:
            if self.armed:
                return ACCEPTED
            if self.mode == OFFBOARD and not self.offboard_stream_ok(t_s):
                return Reply(Result.DENIED, "Arming denied: no offboard setpoints")
            if self.mode == LAND and not force:
                return Reply(Result.DENIED, "Arming denied: in AUTO.LAND")
            self.armed = True
            self._armed_at = t_s
            self._flew = self.landed_state != LandedState.ON_GROUND
            self._reset_integrators()
            self._capture_pending = True
            self._say(t_s, Severity.INFO, "Armed by external command")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.landed_state != LandedState.ON_GROUND and not force:
            return Reply(Result.DENIED, "Disarming denied: not landed")
        self._disarm(t_s, "Disarmed by external command")
        return ACCEPTED

    def _disarm(self, t_s: float, why: str) -> None:
        self.armed = False
        self._failsafe_since = None
        self.landed_state = LandedState.ON_GROUND
        self._land_candidate_since = None
        self._reset_integrators()
        self._say(t_s, Severity.INFO, why)

    def command_set_mode(self, t_s: float, mode: FlightMode) -> Reply:
        """DO_SET_MODE with a PX4 custom mode (also used for NAV_LAND and NAV_TAKEOFF)."""
        if mode not in SUPPORTED_MODES:
            return Reply(Result.DENIED, f"Mode {mode.name} not supported by this vehicle")
        mode = _CANONICAL_MODES[mode]
        if mode == OFFBOARD and not self.offboard_stream_ok(t_s):
            return Reply(Result.DENIED, "Offboard denied: no setpoint stream (need >= 2 Hz)")
        if mode == TAKEOFF and not self.armed:
            return Reply(Result.DENIED, "Takeoff denied: disarmed")
        if mode == self.mode:
            self._failsafe_since = None
            return ACCEPTED
        self._enter_mode(t_s, mode, f"Mode: {mode.name}", Severity.INFO)
        self._failsafe_since = None
        return ACCEPTED

    def _enter_mode(self, t_s: float, mode: FlightMode, text: str, severity: Severity) -> None:
        previous = self.mode
        self.mode = mode
        if mode in POSITION_MODES and (previous not in POSITION_MODES or mode == TAKEOFF):
            self._capture_pending = True
            self._reset_vel_integrator()
        elif mode in POSITION_MODES:
            self._capture_pending = True
        self._say(t_s, severity, text)

    # ------------------------------------------------------------ setpoints

    def _note_setpoint(self, t_s: float, kind: SetpointKind) -> None:
        self._sp_times = (t_s, self._sp_times[0])
        self._sp_kind = kind

    def attitude_setpoint(
        self,
        t_s: float,
        q_ned_frd: Sequence[float],
        rate_frd_rad_s: Sequence[float],
        thrust: float,
        type_mask: int,
    ) -> Reply:
        """SET_ATTITUDE_TARGET: validated, then kept for the attitude loop (applied in OFFBOARD).

        Args:
            q_ned_frd: (w, x, y, z) attitude of FRD in NED (ignored with bit 128).
            rate_frd_rad_s: body rates FRD, feed-forward with an attitude, or the rate
                setpoint without one (each axis ignored with bits 1, 2, 4).
            thrust: collective thrust, fraction 0..1 of the maximum (ignored with bit 64).
            type_mask: ATTITUDE_TARGET_TYPEMASK bits.
        """
        type_mask = int(type_mask)
        use_att = not type_mask & TYPEMASK_ATTITUDE_IGNORE
        use_thrust = not type_mask & TYPEMASK_THRUST_IGNORE
        rate_given = tuple(not type_mask & bit for bit in _RATE_IGNORE_BITS)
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
        self._sp_q = q_new if use_att else None
        self._sp_rates = (rates_flu[0], rates_flu[1], rates_flu[2])
        self._sp_rate_given = rate_given  # type: ignore[assignment]
        if thrust_value is not None:
            self._sp_thrust = thrust_value
        self._sp_type_mask = type_mask
        self._note_setpoint(t_s, SetpointKind.ATTITUDE)
        return ACCEPTED

    def actuator_setpoint(self, t_s: float, controls: Sequence[float], armed_flag: bool) -> Reply:
        """HIL_ACTUATOR_CONTROLS: controls[0..3] normalised 0..1 in PX4 motor order.

        ``armed_flag`` is the frame's MAV_MODE_FLAG_SAFETY_ARMED: a frame that says its
        outputs are disarmed commands every motor to 0.
        """
        values = [float(v) for v in controls[:MOTOR_COUNT]]
        if len(values) != MOTOR_COUNT:
            return Reply(Result.DENIED, "Setpoint rejected: need 4 motor commands")
        a, b, c, d = values
        lo, hi = _MOTOR_SETPOINT_LO, _MOTOR_SETPOINT_HI
        # the range test is False for NaN too, so it is the finiteness test as well
        if not (lo <= a <= hi and lo <= b <= hi and lo <= c <= hi and lo <= d <= hi):
            for v in values:
                if not lo <= v <= hi:
                    return Reply(Result.DENIED, f"Setpoint rejected: motor command {v:.3g}")
        self._sp_motors = [
            0.0 if a < 0.0 else (1.0 if a > 1.0 else a),
            0.0 if b < 0.0 else (1.0 if b > 1.0 else b),
            0.0 if c < 0.0 else (1.0 if c > 1.0 else c),
            0.0 if d < 0.0 else (1.0 if d > 1.0 else d),
        ]
        self._sp_motors_armed = bool(armed_flag)
        self._note_setpoint(t_s, SetpointKind.MOTORS)
        return ACCEPTED

    # ------------------------------------------------------------ the periodic update

    def update(self, t_s: float, meas: Measurement) -> list[float]:
        """One controller cycle at time ``t_s``: modes, failsafes, landing, motor command.

        Returns the normalised motor command (4 floats, 0..1, PX4 order) to hold until the
        next cycle; also kept in :attr:`motor_command`.
        """
        dt = 0.0 if self._last_t is None else min(max(t_s - self._last_t, 0.0), 0.05)
        self._last_t = t_s
        if type(meas) is FlatMeasurement:
            flat = meas.flat
            pos, vel = flat[6:9], flat[9:12]
        else:
            pos = meas.pos_nwu_m.tolist()
            vel = meas.vel_nwu_m_s.tolist()
        # each check is called only when its first condition holds (a cycle every 4 ms)
        # PX4 raises offboard loss only while armed: a companion that landed, disarmed and
        # stopped streaming leaves the vehicle quietly in Offboard
        if self.mode == OFFBOARD and self.armed:
            self._check_offboard_loss(t_s)
        if self._failsafe_since is not None:
            self._check_failsafe_escalation(t_s)
        if self._capture_pending:
            self._capture(pos, meas)
        self._update_landed(t_s, pos, vel)
        if self.armed and self.landed_state == LandedState.ON_GROUND:
            self._check_auto_disarm(t_s)
        if self.mode == TAKEOFF:
            self._check_takeoff_done(t_s, pos)
        self.motor_command = self._output(t_s, dt, pos, vel, meas)
        return self.motor_command

    def _check_offboard_loss(self, t_s: float) -> None:
        if self.mode != OFFBOARD:
            return
        if t_s - self._sp_times[0] <= self.params["COM_OF_LOSS_T"]:
            return
        self._enter_mode(t_s, HOLD, "Failsafe: offboard setpoints lost, Hold", Severity.WARNING)
        self._failsafe_since = (
            t_s if (self.armed and self.landed_state == LandedState.IN_AIR) else None
        )

    def _check_failsafe_escalation(self, t_s: float) -> None:
        if self._failsafe_since is None or self.mode != HOLD:
            return
        if t_s - self._failsafe_since >= self.params["COM_FAIL_ACT_T"]:
            self._failsafe_since = None
            self._enter_mode(t_s, LAND, "Failsafe: landing", Severity.WARNING)

    def _capture(self, pos: list[float], meas: Measurement) -> None:
        self._capture_pending = False
        self._pos_target = list(pos)
        self._yaw_target = _yaw_of(meas.quat_nwu_flu.tolist())
        if self.mode == TAKEOFF:
            self._pos_target[2] = self._ground_z + self.params["MIS_TAKEOFF_ALT"]

    def _update_landed(self, t_s: float, pos: list[float], vel: list[float]) -> None:
        if not self.armed:
            self.landed_state = LandedState.ON_GROUND
            self._ground_z = min(self._ground_z, pos[2]) if self._flew else pos[2]
            return
        hover = self.params["MPC_THR_HOVER"]
        if self.landed_state == LandedState.ON_GROUND:
            climbed = pos[2] - self._ground_z > TAKEOFF_DETECT_CLIMB_M
            if climbed or vel[2] > TAKEOFF_DETECT_VZ_M_S:
                self.landed_state = LandedState.IN_AIR
                self._flew = True
                self._land_candidate_since = None
            return
        quiet = (
            abs(vel[2]) < LAND_DETECT_VZ_M_S
            and math.hypot(vel[0], vel[1]) < LAND_DETECT_VXY_M_S
            and (self.collective_thrust if self._thrust_demand is None else self._thrust_demand)
            < LAND_DETECT_THRUST_FRACTION * hover
        )
        if not quiet:
            self._land_candidate_since = None
            return
        if self._land_candidate_since is None:
            self._land_candidate_since = t_s
        elif t_s - self._land_candidate_since >= LAND_DETECT_TIME_S:
            self.landed_state = LandedState.ON_GROUND
            self._landed_at = t_s
            self._ground_z = pos[2]
            self._land_candidate_since = None
            self._reset_integrators()
            self._say(t_s, Severity.INFO, "Landing detected")

    def _check_auto_disarm(self, t_s: float) -> None:
        if not self.armed or self.landed_state != LandedState.ON_GROUND:
            return
        if self._flew:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0.0 and t_s - self._landed_at >= delay:
                self._disarm(t_s, "Disarmed by landing")
        else:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay > 0.0 and t_s - self._armed_at >= delay:
                self._disarm(t_s, "Disarmed: no takeoff")

    def _check_takeoff_done(self, t_s: float, pos: list[float]) -> None:
        if (
            self.mode == TAKEOFF
            and self.landed_state == LandedState.IN_AIR
            and pos[2] >= self._pos_target[2] - TAKEOFF_REACHED_M
        ):
            self._enter_mode(t_s, HOLD, "Takeoff complete, Hold", Severity.INFO)

    # ------------------------------------------------------------ control

    def _reset_integrators(self) -> None:
        self._rate_int = [0.0, 0.0, 0.0]
        self._rate_d_state = [0.0, 0.0, 0.0]
        self._prev_rate = None
        self._reset_vel_integrator()

    def _reset_vel_integrator(self) -> None:
        self._vel_int = [0.0, 0.0, 0.0]
        self._prev_vel_err = None

    def _idle(self) -> list[float]:
        self._target_q = None
        self.collective_thrust = 0.0
        self._thrust_demand = 0.0
        self._last_motor_cmd = None
        return [0.0] * MOTOR_COUNT

    def _output(
        self, t_s: float, dt: float, pos: list[float], vel: list[float], meas: Measurement
    ) -> list[float]:
        if not self.armed:
            return self._idle()
        landed = self.landed_state == LandedState.ON_GROUND
        if self.mode == OFFBOARD:
            if self._sp_kind == SetpointKind.MOTORS:
                if t_s - self._sp_times[0] > self.params["COM_MOT_EXP_T"]:
                    return self._motors_expired(t_s, dt, meas, landed)
                self._motor_hold_yaw = None
                self._target_q = None
                cmd = list(self._sp_motors) if self._sp_motors_armed else [0.0] * MOTOR_COUNT
                if cmd != self._last_motor_cmd:
                    self._last_motor_cmd = cmd
                    self._collective_cmd = cmd
                self._thrust_demand = None
                return cmd
            if self._sp_kind == SetpointKind.ATTITUDE:
                return self._offboard_attitude(dt, meas, landed)
            return self._idle()
        if landed and self.mode != TAKEOFF:
            self._reset_integrators()
            return self._idle()
        q_sp, thrust = self._position_control(dt, pos, vel, meas)
        self._target_type_mask = 0
        return self._attitude_control(
            dt, meas, q_sp, (0.0, 0.0, 0.0), (False, False, False), thrust, landed
        )

    def _motors_expired(
        self, t_s: float, dt: float, meas: Measurement, landed: bool
    ) -> list[float]:
        """The motor path's command is older than COM_MOT_EXP_T: level at hover thrust (idle
        on the ground) until new commands come or the setpoint-loss failsafe takes over."""
        if self._motor_hold_yaw is None:
            self._motor_hold_yaw = _yaw_of(meas.quat_nwu_flu.tolist())
            # the rate loop has not run on the motor path: its integrators are stale
            self._reset_integrators()
            self._say(t_s, Severity.WARNING, "Motor commands stopped: holding level")
        if landed:
            return self._idle()
        hover = self.params["MPC_THR_HOVER"]
        self._target_type_mask = 0
        self._thrust_demand = hover
        q_level = _quat_from_thrust_yaw((0.0, 0.0, 1.0), self._motor_hold_yaw)
        return self._attitude_control(
            dt, meas, q_level, (0.0, 0.0, 0.0), (False, False, False), hover, landed
        )

    def _offboard_attitude(self, dt: float, meas: Measurement, landed: bool) -> list[float]:
        thrust = self._sp_thrust if self._sp_thrust is not None else self.params["MPC_THR_HOVER"]
        # attitude_setpoint admits only an attitude or roll and pitch rates: q_sp None means
        # a rate setpoint
        q_sp = self._sp_q
        self._target_type_mask = self._sp_type_mask
        self._thrust_demand = thrust
        return self._attitude_control(
            dt, meas, q_sp, self._sp_rates, self._sp_rate_given, thrust, landed
        )

    def _position_control(
        self, dt: float, pos: list[float], vel: list[float], meas: Measurement
    ) -> tuple[tuple[float, float, float, float], float]:
        """Cascaded P position / PID velocity control (NWU) to a thrust vector and attitude."""
        tgt = self._pos_target
        vx_sp = XY_POS_P * (tgt[0] - pos[0])
        vy_sp = XY_POS_P * (tgt[1] - pos[1])
        vxy = math.hypot(vx_sp, vy_sp)
        if vxy > XY_VEL_MAX_M_S:
            vx_sp *= XY_VEL_MAX_M_S / vxy
            vy_sp *= XY_VEL_MAX_M_S / vxy
        if self.mode == LAND:
            vz_sp = -self.params["MPC_LAND_SPEED"]
        else:
            vz_sp = min(max(Z_POS_P * (tgt[2] - pos[2]), -Z_VEL_MAX_DN_M_S), Z_VEL_MAX_UP_M_S)
        err = [vx_sp - vel[0], vy_sp - vel[1], vz_sp - vel[2]]
        derr = (
            [0.0, 0.0, 0.0]
            if self._prev_vel_err is None or dt <= 0.0
            else [(err[i] - self._prev_vel_err[i]) / dt for i in range(3)]
        )
        self._prev_vel_err = err
        gains_p = (XY_VEL_P, XY_VEL_P, Z_VEL_P)
        gains_i = (XY_VEL_I, XY_VEL_I, Z_VEL_I)
        gains_d = (XY_VEL_D, XY_VEL_D, 0.0)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            vi = self._vel_int[i] + gains_i[i] * err[i] * dt
            self._vel_int[i] = min(max(vi, -VEL_INTEGRAL_LIMIT_M_S2), VEL_INTEGRAL_LIMIT_M_S2)
            acc[i] = gains_p[i] * err[i] + self._vel_int[i] + gains_d[i] * derr[i]
        hover = self.params["MPC_THR_HOVER"]
        # normalised thrust vector: F = m (a + g e_z), thrust fraction = hover * |a + g e_z| / g
        tz = min(max(hover * (acc[2] + self._g) / self._g, THRUST_MIN_NORM), THRUST_MAX_NORM)
        tx = hover * acc[0] / self._g
        ty = hover * acc[1] / self._g
        txy = math.hypot(tx, ty)
        txy_max = tz * math.tan(TILT_MAX_RAD)
        if txy > txy_max:
            tx *= txy_max / txy
            ty *= txy_max / txy
        norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if norm > THRUST_MAX_NORM:
            # keep the vertical component first
            txy_room = math.sqrt(max(THRUST_MAX_NORM**2 - tz * tz, 0.0))
            if txy > txy_room and txy > 0.0:
                scale = txy_room / math.hypot(tx, ty)
                tx *= scale
                ty *= scale
            norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        # the land detector looks at the vertical demand: tilt and torque on the ground
        # (integrators pushing against it) must not look like flying
        self._thrust_demand = tz
        return _quat_from_thrust_yaw((tx, ty, tz), self._yaw_target), norm

    def _attitude_control(
        self,
        dt: float,
        meas: Measurement,
        q_sp: tuple[float, float, float, float] | None,
        rate_ff: tuple[float, float, float],
        rate_given: tuple[bool, bool, bool],
        thrust: float,
        landed: bool,
    ) -> list[float]:
        """Attitude P (PX4) + rate PID on angular acceleration, then allocation."""
        if type(meas) is FlatMeasurement:
            flat = meas.flat
            q, rate = flat[12:16], flat[0:3]
        else:
            q = meas.quat_nwu_flu.tolist()
            rate = meas.gyro_flu_rad_s.tolist()
        p = self.params
        limits = (
            math.radians(p["MC_ROLLRATE_MAX"]),
            math.radians(p["MC_PITCHRATE_MAX"]),
            math.radians(p["MC_YAWRATE_MAX"]),
        )
        if q_sp is not None:
            att_rate = attitude_rate_setpoint(
                q, q_sp, (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
            )
            rate_sp = [att_rate[i] + rate_ff[i] for i in range(3)]
        else:
            rate_sp = [rate_ff[i] if rate_given[i] else 0.0 for i in range(3)]
        rate_sp = [min(max(rate_sp[i], -limits[i]), limits[i]) for i in range(3)]
        self._target_q = q_sp if q_sp is not None else (q[0], q[1], q[2], q[3])
        self._target_rates = (rate_sp[0], rate_sp[1], rate_sp[2])

        # derivative of the measured rate through a first-order low-pass
        if self._prev_rate is None or dt <= 0.0:
            d_rate = [0.0, 0.0, 0.0]
        else:
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * RATE_D_CUTOFF_HZ))
            d_rate = []
            for i in range(3):
                raw = (rate[i] - self._prev_rate[i]) / dt
                self._rate_d_state[i] += alpha * (raw - self._rate_d_state[i])
                d_rate.append(self._rate_d_state[i])
        self._prev_rate = rate
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            err = rate_sp[i] - rate[i]
            if not landed:
                vi = self._rate_int[i] + RATE_I[i] * err * dt
                self._rate_int[i] = min(
                    max(vi, -RATE_INTEGRAL_LIMIT_RAD_S2), RATE_INTEGRAL_LIMIT_RAD_S2
                )
            acc[i] = RATE_P[i] * err + self._rate_int[i] - RATE_D[i] * d_rate[i]
        i0, i1, i2, i3, i4, i5, i6, i7, i8 = self._I
        wx, wy, wz = rate
        lx = i0 * wx + i1 * wy + i2 * wz
        ly = i3 * wx + i4 * wy + i5 * wz
        lz = i6 * wx + i7 * wy + i8 * wz
        torque = (
            i0 * acc[0] + i1 * acc[1] + i2 * acc[2] + (wy * lz - wz * ly),
            i3 * acc[0] + i4 * acc[1] + i5 * acc[2] + (wz * lx - wx * lz),
            i6 * acc[0] + i7 * acc[1] + i8 * acc[2] + (wx * ly - wy * lx),
        )
        thrust_n = thrust * self.max_thrust_n
        motor_thrust = self.allocator.motor_thrusts_n(torque, thrust_n)
        self.collective_thrust = sum(motor_thrust) / self.max_thrust_n
        self._last_motor_cmd = None
        return self.allocator.commands_for_thrusts(motor_thrust)

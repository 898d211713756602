"""The MAVLink shell: a pymavlink connection speaking for the companion.

It identifies itself as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, component
MAV_COMP_ID_ONBOARD_COMPUTER) with a 1 Hz heartbeat, finds the vehicle by its heartbeat,
sends COMMAND_LONG with acknowledgement, retries and typed errors, reads parameters
(PARAM_REQUEST_READ), decodes ATTITUDE and LOCAL_POSITION_NED into the paper's frames (through
:mod:`companion.frames`, the only converter) and sends the two setpoint messages of the
contract (DESIGN section 5).

How a flight stack hands control to the companion (PX4 OFFBOARD, ArduCopter GUIDED) is an
:class:`AutopilotProfile`, chosen from the heartbeat's autopilot by :func:`resolve_autopilot`;
the profiles and the pre-flight verdicts on ArduPilot parameters are pure.

Every packet in either direction can go to a :class:`companion.flightlog.FlightLog`.
Malformed or unknown input is counted and dropped; it never raises out of :meth:`Link.recv`.
The wall clock is injected (``clock``) so timeouts are testable; the maths it calls is pure.
"""

from __future__ import annotations

import binascii
import contextlib
import math
import os
import select
import struct
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion import frames
from companion.esc_status import ESC_STATUS_CRC_EXTRA, ESC_STATUS_ID, unpack_esc_status
from companion.flightlog import FlightLog
from companion.scheduler import DeadlineScheduler
from companion.signing import LinkSigning
from companion.state import VehicleState
from companion.wire import BIT_REVERSED as _BIT_REVERSED
from companion.wire import (
    INCOMPAT_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    V2_CHECKSUM_LEN,
    V2_HEADER_LEN,
    FastFrame,
    FrameEncoder,
    frame_size,
    next_magic,
)

mavlink = mavutil.mavlink

DEFAULT_URL = "udpin:0.0.0.0:14540"
DEFAULT_BAUD = 57600
COMPANION_SYSTEM_ID = 1
COMPANION_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
COMPANION_SIGNING_LINK_ID = 1
"""The companion's MAVLink signing link id (the SITL's streams have their own)."""
HEARTBEAT_SLACK_S = 1e-3
"""Polled this early before a heartbeat deadline (the scheduler has its own tolerance)."""
COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 3
MS_PER_S = 1000.0
US_PER_S = 1_000_000
MAX_MESSAGES_PER_RECV = 64
"""Bound on how many buffered messages one :meth:`Link.drain` call handles."""
MAX_DATAGRAMS_PER_PUMP = 64
"""Bound on how many waiting datagrams one :meth:`Link.pump` call handles."""
UDP_MAX_DATAGRAM = 65535
MAX_PORT = 65535
MS_PER_S_INT = 1000

PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_LAND = 6
COPTER_MODE_GUIDED = mavlink.COPTER_MODE_GUIDED
"""ArduCopter's GUIDED: the custom_mode number (4) in HEARTBEAT and MAV_CMD_DO_SET_MODE."""
COPTER_MODE_LAND = mavlink.COPTER_MODE_LAND
"""ArduCopter's LAND (9): descends where it is and disarms on touchdown."""
GUID_OPTIONS = "GUID_OPTIONS"
GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3
"""GUID_OPTIONS bit 3 (8): SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate."""
ATC_ANGLE_BOOST = "ATC_ANGLE_BOOST"
"""ArduCopter's angle boost (default 1): divides the thrust by the cosine of the tilt."""
PARAM_ID_LEN = 16
"""PARAM_REQUEST_READ and PARAM_VALUE carry names of 16 characters at most."""
PARAM_INDEX_BY_NAME = -1
PARAM_FLOAT_TOLERANCE = 1e-6
"""Relative difference a PARAM_VALUE (float32) may have from the value set."""
"""PARAM_REQUEST_READ's param_index that asks by name."""
AUTOPILOT_AUTO = "auto"
AUTOPILOT_PX4 = "px4"
AUTOPILOT_ARDUPILOT = "ardupilot"
AUTOPILOT_CHOICES = (AUTOPILOT_AUTO, AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT)
HIL_CONTROLS_COUNT = 16
MOTOR_COUNT = 4
_IDLE_12 = (0.0,) * (HIL_CONTROLS_COUNT - MOTOR_COUNT)
MAX_SKEW_S = 0.05
"""ATTITUDE and LOCAL_POSITION_NED further apart than this do not make one state."""

_NOT_VEHICLE_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
    }
)

_PARSE_ERRORS = (
    mavlink.MAVError,
    struct.error,
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    UnicodeDecodeError,
    AttributeError,
)
"""What pymavlink raises on garbage; caught so bad input never stops the companion."""


class LinkError(RuntimeError):
    """Base of every error of the MAVLink link."""


class ConnectError(LinkError):
    """The connection URL cannot be opened."""


class VehicleNotFoundError(LinkError):
    """No vehicle heartbeat arrived in time."""


class CommandError(LinkError):
    """A command was not accepted; ``command`` and ``result`` say which and how."""

    def __init__(self, command: int, result: int | None, message: str) -> None:
        self.command = command
        self.result = result
        super().__init__(message)


class CommandDeniedError(CommandError):
    """The vehicle answered MAV_RESULT_DENIED."""


class CommandUnsupportedError(CommandError):
    """The vehicle answered MAV_RESULT_UNSUPPORTED."""


class CommandFailedError(CommandError):
    """The vehicle answered FAILED, TEMPORARILY_REJECTED or CANCELLED."""


class CommandTimeoutError(CommandError):
    """No acknowledgement after every retry."""


class ParamTimeoutError(LinkError):
    """No PARAM_VALUE for a PARAM_REQUEST_READ after every retry; ``name`` says which."""

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(message)


class ParamMismatchError(ParamTimeoutError):
    """A parameter the vehicle reads back with another value than the one set."""


class UnknownAutopilotError(ValueError):
    """An autopilot choice other than auto, px4 or ardupilot."""


def command_name(command: int) -> str:
    """MAV_CMD name of a command id (its number when unknown)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


def result_name(result: int) -> str:
    """MAV_RESULT name of an acknowledgement result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def error_for_result(command: int, result: int) -> CommandError:
    """The typed error for a refusing COMMAND_ACK result."""
    text = f"{command_name(command)} refused: {result_name(result)}"
    if result == mavlink.MAV_RESULT_DENIED:
        return CommandDeniedError(command, result, text)
    if result == mavlink.MAV_RESULT_UNSUPPORTED:
        return CommandUnsupportedError(command, result, text)
    return CommandFailedError(command, result, text)


class _Due(Enum):
    RESEND = "resend"
    EXPIRE = "expire"


@dataclass(kw_only=True)
class _Resent:
    """A request resent on timeout (``retries`` times, ``timeout_s`` apart) until settled."""

    timeout_s: float
    retries: int
    deadline_s: float
    sends: int = 1
    done: bool = False

    @property
    def pending(self) -> bool:
        """True until answered, refused or timed out."""
        return not self.done

    def poll(self, now_s: float) -> _Due | None:
        """At ``now_s``: RESEND when the deadline passed with a retry left (counted, deadline
        moved on), EXPIRE when it passed with none left, else None."""
        if now_s < self.deadline_s:
            return None
        if self.sends <= self.retries:
            self.sends += 1
            self.deadline_s = now_s + self.timeout_s
            return _Due.RESEND
        return _Due.EXPIRE


@dataclass(kw_only=True)
class PendingCommand(_Resent):
    """A COMMAND_LONG in flight: resent on timeout, settled by its COMMAND_ACK."""

    command: int
    params: tuple[float, ...]
    result: int | None = None
    error: CommandError | None = None

    @property
    def accepted(self) -> bool:
        """True once the vehicle answered MAV_RESULT_ACCEPTED."""
        return self.done and self.error is None


@dataclass(kw_only=True)
class PendingParam(_Resent):
    """A PARAM_REQUEST_READ in flight: resent on timeout, settled by a PARAM_VALUE of its name."""

    name: str
    value: float | None = None
    error: ParamTimeoutError | None = None

    @property
    def waited_s(self) -> float:
        """How long an unanswered read waits in all, s (every send's timeout)."""
        return self.timeout_s * (self.retries + 1)


@dataclass
class VehicleInfo:
    """What the vehicle's heartbeats say."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    last_heartbeat_s: float = -math.inf
    heartbeats: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    sys_states: int = 0
    """How many EXTENDED_SYS_STATE messages said the landed state."""
    address: tuple[str, int] | None = None
    """The UDP address its heartbeat came from (None on a stream link): the only one heard."""
    attitude_target: tuple[tuple[float, ...], float] | None = None
    """The last ATTITUDE_TARGET: the attitude it flies (q of FRD in NED) and thrust 0..1."""
    attitude_targets: int = 0
    motor_outputs_pwm_us: tuple[float, ...] | None = None
    """The last PWM motor report (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW): the motors'
    outputs in PX4 order, us."""
    motor_outputs_time_s: float = -math.inf
    """Its time_usec, on the vehicle's clock, s."""
    motor_output_reports: int = 0

    @property
    def armed(self) -> bool:
        """SAFETY_ARMED is set in base_mode."""
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def px4_main_mode(self) -> int:
        """PX4 main mode from custom_mode (main_mode << 16 | sub_mode << 24)."""
        return (self.custom_mode >> 16) & 0xFF

    @property
    def px4_sub_mode(self) -> int:
        """PX4 sub mode from custom_mode."""
        return (self.custom_mode >> 24) & 0xFF

    @property
    def offboard(self) -> bool:
        """The vehicle reports PX4 OFFBOARD."""
        return px4_offboard(self.base_mode, self.custom_mode)

    @property
    def guided(self) -> bool:
        """The vehicle reports ArduCopter GUIDED."""
        return copter_guided(self.base_mode, self.custom_mode)


def px4_offboard(base_mode: int, custom_mode: int) -> bool:
    """HEARTBEAT modes that say PX4 OFFBOARD: the custom-mode flag and main mode 6 (PX4 packs
    main_mode << 16 | sub_mode << 24 into custom_mode)."""
    return (
        bool(base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        and (custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD
    )


def copter_guided(base_mode: int, custom_mode: int) -> bool:
    """HEARTBEAT modes that say ArduCopter GUIDED: the custom-mode flag and custom_mode 4
    (ArduCopter's custom_mode is its mode number, nothing packed)."""
    return (
        bool(base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        and custom_mode == COPTER_MODE_GUIDED
    )


@dataclass(frozen=True)
class AutopilotProfile:
    """How one flight stack hands control to the companion and takes it back (pure data).

    ``control_mode_params`` are MAV_CMD_DO_SET_MODE's param1..3 for the mode in which the
    vehicle follows the companion's setpoints; ``in_charge`` tells that mode from the
    HEARTBEAT's base_mode and custom_mode; ``land_command`` and ``land_params`` ask the
    vehicle to land by itself (the failsafes that cannot control any more).
    """

    name: str
    control_mode: str
    control_mode_params: tuple[float, ...]
    in_charge: Callable[[int, int], bool]
    land_command: int
    land_params: tuple[float, ...]
    land_action: str
    motor_output: bool
    preflight_params: tuple[str, ...] = ()
    motor_report_messages: tuple[int, ...] = (
        mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
        ESC_STATUS_ID,
    )
    """The messages in which the stack reports its motors: PX4's ACTUATOR_OUTPUT_STATUS
    (the mixer's PWM) and ESC_STATUS (rotor speeds, with ESC telemetry); ArduPilot's
    SERVO_OUTPUT_RAW."""


PX4_PROFILE = AutopilotProfile(
    name=AUTOPILOT_PX4,
    control_mode="OFFBOARD",
    control_mode_params=(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD, 0),
    in_charge=px4_offboard,
    land_command=mavlink.MAV_CMD_NAV_LAND,
    land_params=(0, 0, 0, math.nan, math.nan, math.nan, 0),
    land_action="MAV_CMD_NAV_LAND",
    motor_output=True,
)
"""PX4: OFFBOARD (main mode 6); per-motor HIL_ACTUATOR_CONTROLS exists (the SITL takes it)."""

_UNUSED_PARAMS_3_TO_7 = (0.0,) * 5
"""Zeros, not NaN, for DO_SET_MODE's unused params on ArduPilot: it converts COMMAND_LONG to
COMMAND_INT, whose x and y are integers."""

ARDUPILOT_PROFILE = AutopilotProfile(
    name=AUTOPILOT_ARDUPILOT,
    control_mode="GUIDED",
    control_mode_params=(
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        COPTER_MODE_GUIDED,
        *_UNUSED_PARAMS_3_TO_7,
    ),
    in_charge=copter_guided,
    # ArduCopter answers MAV_CMD_NAV_LAND by switching to LAND too; asking for the mode
    # directly goes through the same DO_SET_MODE path that entered GUIDED.
    land_command=mavlink.MAV_CMD_DO_SET_MODE,
    land_params=(
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        COPTER_MODE_LAND,
        *_UNUSED_PARAMS_3_TO_7,
    ),
    land_action="LAND mode",
    motor_output=False,
    preflight_params=(GUID_OPTIONS, ATC_ANGLE_BOOST),
    motor_report_messages=(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
)
"""ArduCopter: GUIDED (custom mode 4) with SET_ATTITUDE_TARGET; no per-motor offboard input."""


def resolve_autopilot(heartbeat_autopilot: int, choice: str = AUTOPILOT_AUTO) -> AutopilotProfile:
    """The profile to fly with: ``choice`` px4 or ardupilot as asked; auto from the
    HEARTBEAT's autopilot (MAV_AUTOPILOT_ARDUPILOTMEGA is ArduPilot, anything else keeps
    the PX4 behaviour this companion always had). :class:`UnknownAutopilotError` otherwise."""
    if choice == AUTOPILOT_PX4:
        return PX4_PROFILE
    if choice == AUTOPILOT_ARDUPILOT:
        return ARDUPILOT_PROFILE
    if choice != AUTOPILOT_AUTO:
        raise UnknownAutopilotError(
            f"autopilot must be one of {', '.join(AUTOPILOT_CHOICES)}, got {choice!r}"
        )
    if heartbeat_autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT_PROFILE
    return PX4_PROFILE


def autopilot_name(heartbeat_autopilot: int) -> str:
    """MAV_AUTOPILOT name of a heartbeat's autopilot (its number when unknown)."""
    entry = mavlink.enums["MAV_AUTOPILOT"].get(heartbeat_autopilot)
    return entry.name if entry is not None else str(heartbeat_autopilot)


def motor_output_refusal(profile: AutopilotProfile) -> str | None:
    """Why the per-motor output cannot fly this stack, or None when it can."""
    if profile.motor_output:
        return None
    return (
        f"{profile.name} takes no per-motor commands from a companion (HIL_ACTUATOR_CONTROLS "
        f"is PX4's simulator input); use --output attitude (SET_ATTITUDE_TARGET in "
        f"{profile.control_mode})"
    )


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


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """True for a heartbeat of an autopilot, not of a ground station or companion."""
    return mav_type not in _NOT_VEHICLE_TYPES and autopilot != mavlink.MAV_AUTOPILOT_INVALID


def _state_signs() -> np.ndarray | None:
    """The conversions of :mod:`companion.frames` that a state needs, as one sign vector
    over (pos, vel, euler, rate); None if any of them is not an elementwise sign change."""
    ones = np.ones(3)
    signs = np.concatenate(
        [
            frames.ned_to_nwu(ones),
            frames.ned_to_nwu(ones),
            frames.euler_ned_frd_to_nwu_flu(ones),
            frames.frd_to_flu(ones),
        ]
    )
    probe = np.array([0.3, -0.7, 1.1])
    convert = (
        frames.ned_to_nwu,
        frames.ned_to_nwu,
        frames.euler_ned_frd_to_nwu_flu,
        frames.frd_to_flu,
    )
    for k, fn in enumerate(convert):
        if not np.array_equal(fn(probe), probe * signs[3 * k : 3 * k + 3]):
            return None
    return signs


_STATE_SIGNS = _state_signs()


def state_from_fields(attitude: Sequence[float], local_position: Sequence[float]) -> VehicleState:
    """A state from the unpacked ATTITUDE and LOCAL_POSITION_NED fields (wire order:
    time_boot_ms, then roll, pitch, yaw, rollspeed, pitchspeed, yawspeed / x, y, z, vx, vy,
    vz; NED/FRD) in NWU/FLU, at the attitude's time."""
    if _STATE_SIGNS is None:
        return state_from_mavlink(
            int(attitude[0]), attitude[1:4], attitude[4:7], local_position[1:4], local_position[4:7]
        )
    # One array for the four vectors: the frames' sign changes in one multiplication (this
    # runs every control period).
    v = np.array((*local_position[1:7], *attitude[1:7]), dtype=float)
    v *= _STATE_SIGNS
    return VehicleState(attitude[0] / MS_PER_S, v[0:3], v[3:6], v[6:9], v[9:12])


def state_from_mavlink(
    time_boot_ms: int,
    euler_ned_frd_rad: Sequence[float],
    rate_frd_rad_s: Sequence[float],
    pos_ned_m: Sequence[float],
    vel_ned_m_s: Sequence[float],
) -> VehicleState:
    """ATTITUDE and LOCAL_POSITION_NED fields to a :class:`VehicleState` in NWU/FLU."""
    return VehicleState(
        t_s=time_boot_ms / MS_PER_S,
        pos_nwu_m=frames.ned_to_nwu(pos_ned_m),
        vel_nwu_m_s=frames.ned_to_nwu(vel_ned_m_s),
        euler_rad=frames.euler_ned_frd_to_nwu_flu(euler_ned_frd_rad),
        rate_flu_rad_s=frames.frd_to_flu(rate_frd_rad_s),
    )


class TelemetryAssembler:
    """Pairs ATTITUDE with LOCAL_POSITION_NED into fresh states (pure: fields in, state out).

    A state is fresh when both messages arrived since the previous state, both stamped later
    than it and within :data:`MAX_SKEW_S` of each other; its time is the attitude's.
    Non-finite fields are rejected (counted in ``rejected``).
    """

    def __init__(self) -> None:
        # The messages' fields in wire order: (time_boot_ms, three floats, three floats).
        self._attitude: tuple | None = None
        self._position: tuple | None = None
        self._last_ms = -1
        self.rejected = 0
        self.states = 0

    @property
    def last_time_s(self) -> float | None:
        """Time of the last fresh state, or None."""
        return None if self._last_ms < 0 else self._last_ms / MS_PER_S

    def attitude(
        self,
        time_boot_ms: int,
        euler_ned_frd_rad: Sequence[float],
        rate_frd_rad_s: Sequence[float],
    ) -> VehicleState | None:
        """Feed ATTITUDE; returns a fresh state when this completes one."""
        return self.attitude_fields((int(time_boot_ms), *euler_ned_frd_rad, *rate_frd_rad_s))

    def local_position(
        self, time_boot_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]
    ) -> VehicleState | None:
        """Feed LOCAL_POSITION_NED; returns a fresh state when this completes one."""
        return self.local_position_fields((int(time_boot_ms), *pos_ned_m, *vel_ned_m_s))

    def attitude_fields(self, fields: tuple) -> VehicleState | None:
        """Feed ATTITUDE as its 7 wire-order fields (time_boot_ms first)."""
        if not self._usable(fields):
            return None
        self._attitude = fields
        return self._emit() if self._position is not None else None

    def local_position_fields(self, fields: tuple) -> VehicleState | None:
        """Feed LOCAL_POSITION_NED as its 7 wire-order fields (time_boot_ms first)."""
        if not self._usable(fields):
            return None
        self._position = fields
        return self._emit() if self._attitude is not None else None

    def _usable(self, fields: tuple) -> bool:
        # A sum is finite only when every term is (an overflow to inf is rejected too).
        if fields[0] <= self._last_ms or not math.isfinite(sum(fields)):
            self.rejected += 1
            return False
        return True

    def _emit(self) -> VehicleState | None:
        att = self._attitude
        pos = self._position
        if att is None or pos is None:
            return None
        t_att = att[0]
        t_pos = pos[0]
        if abs(t_att - t_pos) > MAX_SKEW_S * MS_PER_S:
            # Keep the newer half: the older one can never pair with anything fresh.
            if t_att < t_pos:
                self._attitude = None
            else:
                self._position = None
            return None
        self._attitude = None
        self._position = None
        self._last_ms = t_att
        self.states += 1
        return state_from_fields(att, pos)


_LISTEN_SCHEMES = ("udpin", "tcpin")
_NETWORK_SCHEMES = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")


def url_problem(url: str) -> str | None:
    """What is wrong with a network connection URL's port (``udpin:HOST:PORT`` and the
    like: 1..65535, or 0 to listen on any free port), or None; other URLs (serial devices)
    are left to the opening."""
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in _NETWORK_SCHEMES:
        return None
    _host, sep, port_text = rest.rpartition(":")
    if not sep:
        return "expected HOST:PORT after the scheme"
    try:
        port = int(port_text)
    except ValueError:
        return f"port {port_text!r} is not a number"
    lowest = 0 if scheme in _LISTEN_SCHEMES else 1
    if not lowest <= port <= MAX_PORT:
        return f"port {port} outside {lowest}..{MAX_PORT}"
    return None


MOTOR_REPORT_TYPES = frozenset({"ACTUATOR_OUTPUT_STATUS", "SERVO_OUTPUT_RAW", "ESC_STATUS"})
"""Messages with the mixer's outputs (ESC_STATUS: rotor speeds from ESC telemetry)."""
_ESC_STATUS_UNKNOWN = f"UNKNOWN_{ESC_STATUS_ID}"
_V2_HEADER_LEN = 10


def esc_status_from_frame(frame: bytes | bytearray) -> tuple[int, MotorReport] | None:
    """(source system, report) of a raw unsigned MAVLink 2 ESC_STATUS frame with ESCs 1-4;
    None for anything else or a bad checksum."""
    n = len(frame)
    if n < _V2_HEADER_LEN + 2 or frame[0] != mavlink.PROTOCOL_MARKER_V2 or frame[2] & 1:
        return None
    if frame[7] | (frame[8] << 8) | (frame[9] << 16) != ESC_STATUS_ID:
        return None
    if frame[1] != n - _V2_HEADER_LEN - 2:
        return None
    crc = mavutil.x25crc(bytes(frame[1 : n - 2]))
    crc.accumulate(bytes([ESC_STATUS_CRC_EXTRA]))
    if crc.crc != frame[n - 2] | (frame[n - 1] << 8):
        return None
    index, t_us, rpm = unpack_esc_status(bytes(frame[_V2_HEADER_LEN : n - 2]))
    if index != 0 or t_us <= 0:
        return None
    values = (float(rpm[0]), float(rpm[1]), float(rpm[2]), float(rpm[3]))
    return frame[5], MotorReport("ESC_STATUS", "rpm", t_us / US_PER_S, values)


@dataclass(frozen=True)
class MotorReport:
    """The first four motor outputs of one report, stamped on the vehicle's clock.

    Attributes:
        message: ACTUATOR_OUTPUT_STATUS or SERVO_OUTPUT_RAW (PWM, us) or ESC_STATUS (rpm).
        kind: ``pwm`` or ``rpm`` (:mod:`companion.motor_outputs`).
        t_s: the message's time_usec, s since the vehicle booted.
        values: PWM pulse widths (us) or rotor speeds (rpm), motor order.
    """

    message: str
    kind: str
    t_s: float
    values: tuple[float, float, float, float]


def motor_report_from_message(msg: Any, mtype: str) -> MotorReport | None:
    """The report a motor-output message carries; None for one that says nothing about
    motors 1-4 (fewer than four active outputs, another port or ESC batch, no time)."""
    t_s = float(msg.time_usec) / US_PER_S
    if mtype == "ACTUATOR_OUTPUT_STATUS":
        if msg.active < 4:
            return None
        values = tuple(float(v) for v in msg.actuator[:4])
        kind = "pwm"
    elif mtype == "SERVO_OUTPUT_RAW":
        if msg.port != 0:
            return None
        values = (
            float(msg.servo1_raw),
            float(msg.servo2_raw),
            float(msg.servo3_raw),
            float(msg.servo4_raw),
        )
        kind = "pwm"
    else:
        if msg.index != 0:
            return None
        values = tuple(float(v) for v in msg.rpm[:4])
        kind = "rpm"
    if t_s <= 0.0 or not all(math.isfinite(v) for v in values):
        return None
    return MotorReport(mtype, kind, t_s, values)  # type: ignore[arg-type]


@dataclass
class LinkStats:
    """Counters of the link, reported at the end of a flight."""

    received: int = 0
    sent: int = 0
    bad_packets: int = 0
    foreign: int = 0
    """Messages from another system or component than the vehicle's."""
    foreign_address: int = 0
    """Datagrams from another UDP address than the vehicle's (dropped unread)."""
    command_resends: int = 0
    statustexts: list[str] = field(default_factory=list)


class Link:
    """A pymavlink connection with the companion's identity, commands and setpoints."""

    def __init__(
        self,
        url: str = DEFAULT_URL,
        *,
        baud: int = DEFAULT_BAUD,
        source_system: int = COMPANION_SYSTEM_ID,
        source_component: int = COMPANION_COMPONENT_ID,
        log: FlightLog | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
        signing: LinkSigning | None = None,
    ) -> None:
        """Open ``url`` (any pymavlink connection string: udpin:, udpout:, tcp:, a serial
        device); :class:`ConnectError` when it cannot be opened."""
        problem = url_problem(url)
        if problem is not None:
            raise ConnectError(f"cannot open {url!r}: {problem}")
        try:
            self._conn = mavutil.mavlink_connection(
                url,
                baud=baud,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=True,
            )
        except (OSError, ValueError, OverflowError) as exc:  # OverflowError: port > 65535
            raise ConnectError(f"cannot open {url!r}: {exc}") from exc
        except Exception as exc:  # pyserial's SerialException and friends
            if type(exc).__module__.startswith("serial"):
                raise ConnectError(f"cannot open {url!r}: {exc}") from exc
            raise
        self.url = url
        self._mav = self._conn.mav
        self._mav.robust_parsing = True
        self.signing = signing
        """MAVLink 2 signing (every frame out signed, every frame in checked), or None."""
        if signing is not None:
            signing.attach(self._mav, link_id=COMPANION_SIGNING_LINK_ID, unix_time_s=wall())
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self.log = log
        self.clock = clock
        self.wall = wall
        self.stats = LinkStats()
        self.telemetry = TelemetryAssembler()
        self.vehicle: VehicleInfo | None = None
        self._heartbeat = DeadlineScheduler(heartbeat_period_s)
        self._heartbeat_due_s = -math.inf
        self._pending: dict[int, PendingCommand] = {}
        self._pending_params: dict[str, PendingParam] = {}
        self.params: dict[str, float] = {}
        """Every parameter value the vehicle sent (PARAM_VALUE), by name."""
        self.last_rx_s = -math.inf
        self._datagram_address: tuple[str, int] | None = None
        """The sender of the datagram being handled (None on a stream link)."""
        self._fresh: list[VehicleState] = []
        self._motor_reports: list[MotorReport] = []
        self._mav.set_send_callback(self._on_send)
        # The fast path: datagrams straight from the socket, the loop's messages framed here.
        self._sock = self._conn.port if self._datagrams else None
        self._poller: Any = None
        if self._sock is not None:
            self._poller = select.poll()
            self._poller.register(self._sock.fileno(), select.POLLIN)
        self._inbox: deque[Any] = deque()
        self.last_datagram_s = 0.0
        """How long handling the last datagram took (decode, states, log), s."""
        # msg id -> (unpacker, full payload size, crc_extra byte, assembler input, type name)
        self._fast_rx = {
            cls.id: (cls.unpacker, cls.unpacker.size, bytes([cls.crc_extra]), feed, cls.msgname)
            for cls, feed in (
                (mavlink.MAVLink_attitude_message, self.telemetry.attitude_fields),
                (
                    mavlink.MAVLink_local_position_ned_message,
                    self.telemetry.local_position_fields,
                ),
            )
        }
        if signing is not None:
            # The fast path takes only unsigned frames: on a signed link every frame goes
            # through pymavlink, whose decode asks the signing check.
            self._fast_rx = {}
        v2 = float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0
        self._fast_tx = v2 and self._sock is not None
        self._actuator_encoder = FrameEncoder(
            mavlink.MAVLink_hil_actuator_controls_message, source_system, source_component
        )
        self._attitude_encoder = FrameEncoder(
            mavlink.MAVLink_set_attitude_target_message, source_system, source_component
        )

    # ----- plumbing -------------------------------------------------------------------

    @property
    def local_port(self) -> int | None:
        """The local UDP port (useful with ``udpin:127.0.0.1:0``), None when not UDP."""
        sock = getattr(self._conn, "port", None)
        try:
            return int(sock.getsockname()[1]) if sock is not None else None
        except (OSError, AttributeError, TypeError):
            return None

    def close(self) -> None:
        """Close the connection."""
        self._conn.close()

    def _on_send(self, msg: Any) -> None:
        self.stats.sent += 1
        if self.log is not None:
            self.log.packet(msg.get_msgbuf(), self.wall(), self.clock())

    def _send(self, msg: Any) -> None:
        # A link that is down (a serial device unplugged) shows as silence, which the
        # runtime's stale-telemetry and lost-link failsafes handle.
        with contextlib.suppress(OSError):
            self._mav.send(msg)

    def _send_frame(self, frame: bytes) -> None:
        """Send a frame built by a :class:`FrameEncoder` (it used ``self._mav.seq``)."""
        mav = self._mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
        conn = self._conn
        try:
            if conn.udp_server and conn.timeout <= 0:
                for address in conn.clients:
                    self._sock.sendto(frame, address)
            else:
                conn.write(frame)
        except OSError:
            pass
        self.stats.sent += 1
        if self.log is not None:
            self.log.packet(frame, self.wall(), self.clock())

    def _fast_sending(self) -> bool:
        # Signed links keep pymavlink's packing (it signs); the fast frames are unsigned.
        return self._fast_tx and not self._mav.signing.sign_outgoing

    def recv(self, timeout_s: float = 0.0) -> Any | None:
        """Receive and handle one message, waiting up to ``timeout_s``; None when nothing
        (or nothing valid) arrived. Never raises on bad input. Telemetry decoded on the fast
        path comes back as a :class:`FastFrame`, the rest as pymavlink messages."""
        msg = self._recv_one()
        if msg is None and timeout_s > 0:
            if not self._wait_readable(timeout_s):
                return None
            msg = self._recv_one()
        return msg

    def _wait_readable(self, timeout_s: float) -> bool:
        try:
            if self._poller is not None:
                return bool(self._poller.poll(timeout_s * MS_PER_S))
            self._conn.select(timeout_s)
        except (OSError, ValueError):
            return False
        return True

    def drain(self, timeout_s: float = 0.0) -> list[Any]:
        """Every message already waiting (after waiting up to ``timeout_s`` for the first)."""
        first = self.recv(timeout_s)
        if first is None:
            return []
        out = [first]
        while len(out) < MAX_MESSAGES_PER_RECV:
            msg = self._recv_one()
            if msg is None:
                break
            out.append(msg)
        return out

    def pump(self, timeout_s: float = 0.0) -> int:
        """Handle every waiting datagram (after waiting up to ``timeout_s`` for the first)
        without returning the messages; how many messages were handled. The control loop's
        receive: states come out of :meth:`take_states`."""
        if self._sock is None:
            return len(self.drain(timeout_s))
        handled = len(self._inbox)
        self._inbox.clear()
        poll = self._poller.poll
        try:
            ready = poll(timeout_s * MS_PER_S if timeout_s > 0 else 0)
        except (OSError, ValueError):
            return handled
        datagrams = 0
        while ready and datagrams < MAX_DATAGRAMS_PER_PUMP:
            data = self._read_datagram()
            if data is None:
                break
            datagrams += 1
            handled += self._process_datagram(data, None)
            ready = poll(0)
        return handled

    def _read_datagram(self) -> bytes | None:
        """The next datagram (empty when it came from an address other than the vehicle's,
        counted in ``stats.foreign_address``); None when nothing is waiting."""
        conn = self._conn
        try:
            data, address = self._sock.recvfrom(UDP_MAX_DATAGRAM)
        except OSError:  # nothing waiting (EAGAIN), or ICMP refused from a dead peer
            return None
        vehicle = self.vehicle
        if vehicle is not None and vehicle.address is not None and address != vehicle.address:
            self.stats.foreign_address += 1
            return b""
        self._datagram_address = address
        if conn.udp_server:
            if address not in conn.clients:
                conn.clients.add(address)
            if conn.timeout > 0:
                conn.clients_last_alive[address] = time.time()
        elif conn.broadcast:
            conn.last_address = address
        return data

    def _process_datagram(self, data: bytes, inbox: deque[Any] | None) -> int:
        """Handle every frame of one datagram (a frame never continues in the next one over
        UDP); frames go to ``inbox`` when given. How many valid messages it held."""
        now = self.clock()
        stats = self.stats
        size_total = len(data)
        pos = 0
        handled = 0
        records: list[bytes] | None = [] if self.log is not None else None
        fast_rx = self._fast_rx
        crc_hqx = binascii.crc_hqx
        while pos < size_total:
            magic = data[pos]
            if magic == MAGIC_V2 and pos + V2_HEADER_LEN <= size_total:
                # The loop's telemetry, inline: this runs twice per control period.
                payload_end = pos + V2_HEADER_LEN + data[pos + 1]
                fast = fast_rx.get(data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16)
                if (
                    fast is not None
                    and payload_end + V2_CHECKSUM_LEN <= size_total
                    and not data[pos + 2] & INCOMPAT_SIGNED
                ):
                    unpacker, full, crc_extra, feed, mtype = fast
                    frame_end = payload_end + V2_CHECKSUM_LEN
                    # The CRC over header, payload, crc_extra and the sent CRC is 0 when intact.
                    checked = data[pos + 1 : payload_end] + crc_extra + data[payload_end:frame_end]
                    if crc_hqx(checked.translate(_BIT_REVERSED), 0xFFFF) != 0:
                        stats.bad_packets += 1
                        pos += 1
                        continue
                    if payload_end - pos - V2_HEADER_LEN >= full:
                        fields = unpacker.unpack_from(data, pos + V2_HEADER_LEN)
                    else:  # MAVLink 2 trims trailing zeros
                        payload = data[pos + V2_HEADER_LEN : payload_end]
                        fields = unpacker.unpack(payload + bytes(full - len(payload)))
                    sysid = data[pos + 5]
                    vehicle = self.vehicle
                    if (
                        vehicle is None
                        or sysid != vehicle.system_id
                        or data[pos + 6] != vehicle.component_id
                    ):
                        stats.foreign += 1
                    else:
                        self.last_rx_s = now
                        state = feed(fields)
                        if state is not None:
                            self._fresh.append(state)
                    handled += 1
                    if records is not None:
                        records.append(data[pos:frame_end])
                    if inbox is not None:
                        inbox.append(FastFrame(mtype, sysid, data[pos + 6]))
                    pos = frame_end
                    continue
            if magic != MAGIC_V2 and magic != MAGIC_V1:
                stats.bad_packets += 1
                pos = next_magic(data, pos + 1)
                if pos < 0:
                    break
                continue
            size = frame_size(data, pos)
            if size == 0 or pos + size > size_total:
                stats.bad_packets += 1  # a cut frame: the rest of the datagram is lost
                break
            msg = self._frame(data, pos, size, now)
            if msg is None:
                stats.bad_packets += 1
                pos += 1  # resynchronise on the next start byte
                continue
            handled += 1
            if records is not None:
                records.append(data[pos : pos + size])
            if inbox is not None:
                inbox.append(msg)
            pos += size
        stats.received += handled
        if records:
            self.log.packets(records, self.wall(), now)
        self.last_datagram_s = self.clock() - now
        return handled

    def _frame(self, data: bytes, pos: int, size: int, now: float) -> Any | None:
        """Decode and handle one complete frame with pymavlink; None when it is not valid."""
        try:
            msg = self._mav.decode(bytearray(data[pos : pos + size]))
        except _PARSE_ERRORS:
            return None
        if msg is None:
            return None
        mtype = msg.get_type()
        if mtype == _ESC_STATUS_UNKNOWN:
            self._on_esc_status_frame(msg.data)
            return None
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            return None
        try:
            self._handle(msg, mtype, now)
        except _PARSE_ERRORS:
            return None
        return msg

    def _next_message(self) -> Any | None:
        return self._conn.recv_msg()

    def _recv_one(self) -> Any | None:
        if self._sock is not None:
            inbox = self._inbox
            while not inbox:
                data = self._read_datagram()
                if data is None:
                    return None
                self._process_datagram(data, inbox)
            return inbox.popleft()
        try:
            msg = self._next_message()
        except _PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        except OSError:
            return None
        if msg is None:
            return None
        mtype = msg.get_type()
        if mtype == _ESC_STATUS_UNKNOWN:
            self._on_esc_status_frame(msg.data)
            return None
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            self.stats.bad_packets += 1
            return None
        self.stats.received += 1
        now = self.clock()
        if self.log is not None:
            self.log.packet(msg.get_msgbuf(), self.wall(), now)
        try:
            self._handle(msg, mtype, now)
        except _PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        return msg

    def _from_vehicle(self, msg: Any) -> bool:
        vehicle = self.vehicle
        if vehicle is None:
            return False
        return (msg.get_srcSystem(), msg.get_srcComponent()) == (
            vehicle.system_id,
            vehicle.component_id,
        )

    def _handle(self, msg: Any, mtype: str, now: float) -> None:
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, now)
            return
        if not self._from_vehicle(msg):
            self.stats.foreign += 1
            return
        self.last_rx_s = now
        if mtype == "ATTITUDE":
            state = self.telemetry.attitude(
                msg.time_boot_ms,
                (msg.roll, msg.pitch, msg.yaw),
                (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
            )
            if state is not None:
                self._fresh.append(state)
        elif mtype == "LOCAL_POSITION_NED":
            state = self.telemetry.local_position(
                msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            )
            if state is not None:
                self._fresh.append(state)
        elif mtype in MOTOR_REPORT_TYPES:
            report = motor_report_from_message(msg, mtype)
            if report is not None:
                self._motor_reports.append(report)
                if report.kind == "pwm":  # the echo the runtime checks obedience against
                    self.vehicle.motor_outputs_pwm_us = report.values
                    self.vehicle.motor_outputs_time_s = report.t_s
                    self.vehicle.motor_output_reports += 1
        elif mtype == "COMMAND_ACK":
            self._on_ack(msg, now)
        elif mtype == "EXTENDED_SYS_STATE":
            self.vehicle.landed_state = int(msg.landed_state)
            self.vehicle.sys_states += 1
        elif mtype == "ATTITUDE_TARGET":
            self.vehicle.attitude_target = (tuple(float(v) for v in msg.q), float(msg.thrust))
            self.vehicle.attitude_targets += 1
        elif mtype == "PARAM_VALUE":
            self._on_param_value(msg)
        elif mtype == "STATUSTEXT":
            self.stats.statustexts.append(str(msg.text))

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.vehicle is None:
            if not is_vehicle_heartbeat(msg.type, msg.autopilot):
                self.stats.foreign += 1
                return
            self.vehicle = VehicleInfo(src[0], src[1], int(msg.type), int(msg.autopilot))
            self._bind(self._datagram_address)
        elif src != (self.vehicle.system_id, self.vehicle.component_id):
            self.stats.foreign += 1
            return
        self.vehicle.base_mode = int(msg.base_mode)
        self.vehicle.custom_mode = int(msg.custom_mode)
        self.vehicle.system_status = int(msg.system_status)
        self.vehicle.last_heartbeat_s = now
        self.vehicle.heartbeats += 1
        self.last_rx_s = now

    def _bind(self, address: tuple[str, int] | None) -> None:
        """From now on hear only the vehicle's UDP address, and send only there."""
        assert self.vehicle is not None
        self.vehicle.address = address
        conn = self._conn
        if address is not None and self._datagrams and conn.udp_server:
            conn.clients.intersection_update({address})

    def take_states(self) -> list[VehicleState]:
        """Fresh states assembled since the last call, oldest first."""
        out, self._fresh = self._fresh, []
        return out

    def _on_esc_status_frame(self, frame: bytes | bytearray) -> None:
        decoded = esc_status_from_frame(frame)
        if decoded is None:
            self.stats.bad_packets += 1
        elif self.vehicle is not None and decoded[0] == self.vehicle.system_id:
            self._motor_reports.append(decoded[1])

    def take_motor_reports(self) -> list[MotorReport]:
        """Motor-output reports (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS)
        received since the last call, in arrival order."""
        out, self._motor_reports = self._motor_reports, []
        return out

    # ----- heartbeat, commands ----------------------------------------------------------

    def send_heartbeat(self) -> None:
        """Our own heartbeat: an onboard controller, active."""
        self._send(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def service(self, now_s: float | None = None) -> None:
        """Send the heartbeat when due and resend or time out pending commands."""
        now = self.clock() if now_s is None else now_s
        if now >= self._heartbeat_due_s and self._heartbeat.poll(now) is not None:
            self.send_heartbeat()
            # Until the next deadline, polling the scheduler every loop would only say "no".
            self._heartbeat_due_s = self._heartbeat.next_deadline_s() - HEARTBEAT_SLACK_S
        if self._pending_params:
            self._service_params(now)
        if not self._pending:
            return
        for pending in list(self._pending.values()):
            due = pending.poll(now)
            if due is _Due.RESEND:
                self.stats.command_resends += 1
                self._send_command(pending.command, pending.params, pending.sends - 1)
            elif due is _Due.EXPIRE:
                self._settle(
                    pending,
                    None,
                    CommandTimeoutError(
                        pending.command,
                        None,
                        f"{command_name(pending.command)}: no acknowledgement after "
                        f"{pending.sends} sends of {pending.timeout_s:g} s",
                    ),
                )

    def wait_vehicle(
        self, timeout_s: float, on_message: Callable[[Any], None] | None = None
    ) -> VehicleInfo:
        """Heartbeat until a vehicle's heartbeat arrives; :class:`VehicleNotFoundError` after
        ``timeout_s`` of the injected clock."""
        end = self.clock() + timeout_s
        while self.vehicle is None:
            now = self.clock()
            if now >= end:
                raise VehicleNotFoundError(f"no vehicle heartbeat on {self.url} in {timeout_s:g} s")
            self.service(now)
            msg = self.recv(min(0.05, max(0.0, end - now)))
            if msg is not None and on_message is not None:
                on_message(msg)
        return self.vehicle

    def _target(self) -> tuple[int, int]:
        if self.vehicle is None:
            raise LinkError("no vehicle yet: wait for its heartbeat first")
        return self.vehicle.system_id, self.vehicle.component_id

    def _send_command(self, command: int, params: tuple[float, ...], confirmation: int) -> None:
        system, component = self._target()
        self._send(self._mav.command_long_encode(system, component, command, confirmation, *params))

    def start_command(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> PendingCommand:
        """Send a COMMAND_LONG and return its :class:`PendingCommand`; :meth:`recv` settles
        it, :meth:`service` resends it. Unused params go as NaN, as the spec wants."""
        if len(params) > 7:
            raise ValueError("COMMAND_LONG has 7 params")
        full = tuple(float(p) for p in params) + (math.nan,) * (7 - len(params))
        previous = self._pending.get(command)
        if previous is not None:
            self._settle(
                previous,
                None,
                CommandFailedError(command, None, f"{command_name(command)}: superseded"),
            )
        pending = PendingCommand(
            command=command,
            params=full,
            timeout_s=timeout_s,
            retries=retries,
            deadline_s=self.clock() + timeout_s,
        )
        self._pending[command] = pending
        self._send_command(command, full, 0)
        return pending

    def _settle(self, pending: PendingCommand, result: int | None, error: CommandError | None):
        pending.done = True
        pending.result = result
        pending.error = error
        if self._pending.get(pending.command) is pending:
            del self._pending[pending.command]

    def _on_ack(self, msg: Any, now: float) -> None:
        pending = self._pending.get(int(msg.command))
        if pending is None:
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, self._mav.srcSystem):
            return
        result = int(msg.result)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._settle(pending, result, None)
        elif result == mavlink.MAV_RESULT_IN_PROGRESS:
            pending.deadline_s = now + pending.timeout_s
        else:
            self._settle(pending, result, error_for_result(pending.command, result))

    # ----- parameters ------------------------------------------------------------------

    def start_param_read(
        self,
        name: str,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> PendingParam:
        """Send PARAM_REQUEST_READ for ``name`` (by name, index -1) and return its
        :class:`PendingParam`; :meth:`recv` settles it, :meth:`service` resends it."""
        if not name or len(name) > PARAM_ID_LEN:
            raise ValueError(f"a parameter name has 1 to {PARAM_ID_LEN} characters: {name!r}")
        pending = PendingParam(
            name=name, timeout_s=timeout_s, retries=retries, deadline_s=self.clock() + timeout_s
        )
        self._pending_params[name] = pending
        self._send_param_request(name)
        return pending

    def read_param(
        self,
        name: str,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> float:
        """Read a parameter and wait for its value (as PARAM_VALUE's float carries it);
        :class:`ParamTimeoutError` after every retry."""
        return self._wait_param(self.start_param_read(name, timeout_s=timeout_s, retries=retries))

    def _wait_param(self, pending: PendingParam) -> float:
        """Receive until ``pending`` settles; its value, or its error raised."""
        while pending.pending:
            self.recv(min(0.01, pending.timeout_s))
            self.service()
        if pending.error is not None:
            raise pending.error
        assert pending.value is not None
        return pending.value

    def set_param(
        self,
        name: str,
        value: float,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> float:
        """PARAM_SET ``name`` to ``value`` (REAL32) and read it back: the vehicle's
        PARAM_VALUE answer (or, if that is lost, a PARAM_REQUEST_READ's). Returns the value
        read back; :class:`ParamTimeoutError` without one, :class:`ParamMismatchError` when
        the vehicle kept another value (a refusal or a clamp)."""
        if not name or len(name) > PARAM_ID_LEN:
            raise ValueError(f"a parameter name has 1 to {PARAM_ID_LEN} characters: {name!r}")
        pending = PendingParam(
            name=name, timeout_s=timeout_s, retries=retries, deadline_s=self.clock() + timeout_s
        )
        self._pending_params[name] = pending
        system, component = self._target()
        self._send(
            self._mav.param_set_encode(
                system, component, name.encode("ascii"), float(value), mavlink.MAV_PARAM_TYPE_REAL32
            )
        )
        read = self._wait_param(pending)
        # PARAM_VALUE carries a float32: compare at its precision
        if abs(read - value) > PARAM_FLOAT_TOLERANCE * max(1.0, abs(value)):
            raise ParamMismatchError(
                name, f"{name}: set to {value:g}, the vehicle reads back {read:g}"
            )
        return read

    def _send_param_request(self, name: str) -> None:
        system, component = self._target()
        self._send(
            self._mav.param_request_read_encode(
                system, component, name.encode("ascii"), PARAM_INDEX_BY_NAME
            )
        )

    def _service_params(self, now: float) -> None:
        for pending in list(self._pending_params.values()):
            due = pending.poll(now)
            if due is _Due.RESEND:
                self.stats.command_resends += 1
                self._send_param_request(pending.name)
                continue
            if due is None:
                continue
            pending.done = True
            pending.error = ParamTimeoutError(
                pending.name,
                f"PARAM_REQUEST_READ {pending.name}: no PARAM_VALUE after {pending.sends} "
                f"sends of {pending.timeout_s:g} s",
            )
            del self._pending_params[pending.name]

    def _on_param_value(self, msg: Any) -> None:
        name = str(msg.param_id).rstrip("\0")
        value = float(msg.param_value)
        self.params[name] = value
        pending = self._pending_params.pop(name, None)
        if pending is not None:
            pending.done = True
            pending.value = value

    def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
        on_message: Callable[[Any], None] | None = None,
    ) -> int:
        """Send a command and wait for its acceptance (the result code); raises
        :class:`CommandDeniedError`, :class:`CommandUnsupportedError`, :class:`CommandFailedError` or
        :class:`CommandTimeoutError`. ``on_message`` sees every message meanwhile, so a caller
        can keep streaming setpoints (a lock-step vehicle advances only on them)."""
        pending = self.start_command(command, params, timeout_s=timeout_s, retries=retries)
        while pending.pending:
            msg = self.recv(min(0.01, timeout_s))
            if msg is not None and on_message is not None:
                on_message(msg)
            self.service()
        if pending.error is not None:
            raise pending.error
        return int(pending.result or 0)

    def set_message_interval(
        self, message_id: int, rate_hz: float, **kwargs: Any
    ) -> PendingCommand:
        """Ask for ``message_id`` at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL)."""
        interval_us = US_PER_S / rate_hz if rate_hz > 0 else -1.0
        return self.start_command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us, 0.0), **kwargs
        )

    # ----- setpoints, text ----------------------------------------------------------------

    def send_attitude_target(
        self,
        time_s: float,
        attitude_nwu_flu: np.ndarray,
        rate_flu_rad_s: np.ndarray,
        thrust_norm: float,
    ) -> None:
        """SET_ATTITUDE_TARGET from the paper's frames: q of FRD in NED, FRD body rates,
        collective thrust as the 0..1 fraction of the maximum."""
        system, component = self._target()
        q = frames.quat_nwu_flu_to_ned_frd(attitude_nwu_flu).tolist()
        rates = frames.flu_to_frd(rate_flu_rad_s).tolist()
        thrust = float(thrust_norm)
        thrust = 0.0 if thrust < 0.0 else (1.0 if thrust > 1.0 else thrust)
        time_ms = int(time_s * MS_PER_S) & 0xFFFFFFFF
        if self._fast_sending():
            # Wire order: time_boot_ms, q, rates, thrust, target system, component, type_mask.
            self._send_frame(
                self._attitude_encoder.frame(
                    self._mav.seq, time_ms, *q, *rates, thrust, system, component, 0
                )
            )
            return
        self._send(
            self._mav.set_attitude_target_encode(
                time_ms, system, component, 0, q, rates[0], rates[1], rates[2], thrust
            )
        )

    def send_actuator_controls(
        self,
        time_s: float,
        motor_commands: np.ndarray | Sequence[float],
        armed: bool,
        lockstep: bool,
    ) -> None:
        """HIL_ACTUATOR_CONTROLS: controls[0..3] the 0..1 motor commands in PX4 order."""
        values = (
            motor_commands.tolist() if isinstance(motor_commands, np.ndarray) else motor_commands
        )
        cmds = [0.0 if c < 0.0 else (1.0 if c > 1.0 else float(c)) for c in values[:MOTOR_COUNT]]
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        flags = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
        time_us = int(time_s * US_PER_S)
        if self._fast_sending() and len(cmds) == MOTOR_COUNT:
            # Wire order: time_usec, flags, controls[16], mode; the unused controls are 0.
            self._send_frame(
                self._actuator_encoder.frame(self._mav.seq, time_us, flags, *cmds, *_IDLE_12, mode)
            )
            return
        controls = cmds + [0.0] * (HIL_CONTROLS_COUNT - len(cmds))
        self._send(self._mav.hil_actuator_controls_encode(time_us, controls, mode, flags))

    def send_named_values(self, time_boot_ms: int, values: list[tuple[str, float]]) -> None:
        """One NAMED_VALUE_FLOAT per (name, value): names of at most 10 characters, for a
        ground station to plot."""
        for name, value in values:
            self._send(self._mav.named_value_float_encode(time_boot_ms, name.encode(), value))

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """A STATUSTEXT for the vehicle and ground stations (50 characters at most)."""
        self._send(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

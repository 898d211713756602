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

The package, one concept per module: :mod:`.transport` (the connection, :class:`Link`),
:mod:`.receive` (the receive path and the state every frame writes, :class:`LinkReceiver`),
the fast MAVLink v2 frames from :mod:`companion.wire`, :mod:`.telemetry` (states from ATTITUDE and
LOCAL_POSITION_NED), :mod:`.motor_reports`, :mod:`.vehicle_info` (what the heartbeats say),
:mod:`.profiles` (PX4, ArduCopter), :mod:`.preflight` (parameter verdicts), :mod:`.resend`
(requests resent until settled), :mod:`.requests` (the command and parameter handshakes) and
:mod:`.errors`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link.errors import (
    CommandDeniedError,
    CommandError,
    CommandFailedError,
    CommandTimeoutError,
    CommandUnsupportedError,
    ConnectError,
    LinkError,
    ParamMismatchError,
    ParamTimeoutError,
    RequestError,
    UnknownAutopilotError,
    VehicleNotFoundError,
    command_name,
    error_for_result,
    result_name,
)
from companion.link.motor_reports import (
    MOTOR_COUNT,
    MOTOR_REPORT_KINDS,
    MOTOR_REPORT_TYPES,
    US_PER_S,
    MotorReport,
    actuator_output_report,
    esc_status_from_frame,
    motor_report,
    motor_report_from_message,
)
from companion.link.preflight import (
    ATC_ANGLE_BOOST,
    GUID_OPTIONS,
    GUID_OPTIONS_THRUST_AS_THRUST,
    ParamVerdict,
    angle_boost_verdict,
    guid_options_verdict,
    param_int,
    preflight_verdict,
)
from companion.link.profiles import (
    ARDUPILOT_PROFILE,
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_AUTO,
    AUTOPILOT_CHOICES,
    AUTOPILOT_PX4,
    COPTER_MODE_GUIDED,
    COPTER_MODE_LAND,
    PX4_MAIN_MODE_AUTO,
    PX4_MAIN_MODE_OFFBOARD,
    PX4_PROFILE,
    PX4_SUB_MODE_AUTO_LAND,
    PX4_SUB_MODE_AUTO_LOITER,
    AutopilotProfile,
    autopilot_name,
    copter_guided,
    motor_output_refusal,
    px4_offboard,
    resolve_autopilot,
)
from companion.link.receive import (
    MAX_DATAGRAMS_PER_PUMP,
    MAX_MESSAGES_PER_RECV,
    UDP_MAX_DATAGRAM,
    LinkReceiver,
)
from companion.link.requests import PARAM_ID_LEN, PARAM_INDEX_BY_NAME, Requests
from companion.link.resend import (
    PendingCommand,
    PendingParam,
)
from companion.link.stats import LinkStats
from companion.link.telemetry import (
    MAX_SKEW_S,
    MS_PER_S,
    TelemetryAssembler,
    state_from_fields,
    state_from_mavlink,
)
from companion.link.transport import (
    COMMAND_RETRIES,
    COMMAND_TIMEOUT_S,
    COMPANION_COMPONENT_ID,
    COMPANION_SIGNING_LINK_ID,
    COMPANION_SYSTEM_ID,
    DEFAULT_BAUD,
    DEFAULT_URL,
    HEARTBEAT_PERIOD_S,
    HEARTBEAT_SLACK_S,
    HIL_CONTROLS_COUNT,
    MS_PER_S_INT,
    PARAM_FLOAT_TOLERANCE,
    Link,
)
from companion.link.vehicle_info import (
    VehicleInfo,
    is_vehicle_heartbeat,
)
from companion.wire import (
    INCOMPAT_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    V1_HEADER_LEN,
    V2_CHECKSUM_LEN,
    V2_HEADER_LEN,
    V2_SIGNATURE_LEN,
    FastFrame,
    FrameEncoder,
    frame_size,
    next_magic,
    x25_crc,
)

mavlink = mavutil.mavlink

__all__ = [
    "ARDUPILOT_PROFILE",
    "ATC_ANGLE_BOOST",
    "AUTOPILOT_ARDUPILOT",
    "AUTOPILOT_AUTO",
    "AUTOPILOT_CHOICES",
    "AUTOPILOT_PX4",
    "COMMAND_RETRIES",
    "COMMAND_TIMEOUT_S",
    "COMPANION_COMPONENT_ID",
    "COMPANION_SIGNING_LINK_ID",
    "COMPANION_SYSTEM_ID",
    "COPTER_MODE_GUIDED",
    "COPTER_MODE_LAND",
    "DEFAULT_BAUD",
    "DEFAULT_URL",
    "GUID_OPTIONS",
    "GUID_OPTIONS_THRUST_AS_THRUST",
    "HEARTBEAT_PERIOD_S",
    "HEARTBEAT_SLACK_S",
    "HIL_CONTROLS_COUNT",
    "INCOMPAT_SIGNED",
    "MAGIC_V1",
    "MAGIC_V2",
    "MAX_DATAGRAMS_PER_PUMP",
    "MAX_MESSAGES_PER_RECV",
    "MAX_SKEW_S",
    "MOTOR_COUNT",
    "MOTOR_REPORT_KINDS",
    "MOTOR_REPORT_TYPES",
    "MS_PER_S",
    "MS_PER_S_INT",
    "PARAM_FLOAT_TOLERANCE",
    "PARAM_ID_LEN",
    "PARAM_INDEX_BY_NAME",
    "PX4_MAIN_MODE_AUTO",
    "PX4_MAIN_MODE_OFFBOARD",
    "PX4_PROFILE",
    "PX4_SUB_MODE_AUTO_LAND",
    "PX4_SUB_MODE_AUTO_LOITER",
    "UDP_MAX_DATAGRAM",
    "US_PER_S",
    "V1_HEADER_LEN",
    "V2_CHECKSUM_LEN",
    "V2_HEADER_LEN",
    "V2_SIGNATURE_LEN",
    "AutopilotProfile",
    "CommandDeniedError",
    "CommandError",
    "CommandFailedError",
    "CommandTimeoutError",
    "CommandUnsupportedError",
    "ConnectError",
    "FastFrame",
    "FrameEncoder",
    "Link",
    "LinkError",
    "LinkReceiver",
    "LinkStats",
    "MotorReport",
    "ParamMismatchError",
    "ParamTimeoutError",
    "ParamVerdict",
    "PendingCommand",
    "PendingParam",
    "RequestError",
    "Requests",
    "TelemetryAssembler",
    "UnknownAutopilotError",
    "VehicleInfo",
    "VehicleNotFoundError",
    "actuator_output_report",
    "angle_boost_verdict",
    "autopilot_name",
    "command_name",
    "copter_guided",
    "error_for_result",
    "esc_status_from_frame",
    "frame_size",
    "guid_options_verdict",
    "is_vehicle_heartbeat",
    "mavlink",
    "motor_output_refusal",
    "motor_report",
    "motor_report_from_message",
    "next_magic",
    "param_int",
    "preflight_verdict",
    "px4_offboard",
    "resolve_autopilot",
    "result_name",
    "state_from_fields",
    "state_from_mavlink",
    "x25_crc",
]

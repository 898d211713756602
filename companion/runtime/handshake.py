"""The command handshake: what the runtime asks of the vehicle before and around a flight.

:func:`message_intervals` says which messages to ask for at which rate (pure); a
:class:`Commander` sends the COMMAND_LONGs, MAV_CMD_SET_MESSAGE_INTERVALs and parameter
reads with the flight's timeout and retries, each returned as the pending request the
link settles (acknowledged, refused or timed out).
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.esc_status import ESC_STATUS_ID
from companion.link import AutopilotProfile, Link, PendingCommand, PendingParam, mavlink
from companion.runtime.config import (
    MOTOR_OUTPUTS_PWM,
    MOTOR_OUTPUTS_RPM,
    OUTPUT_MOTORS,
    FlightConfig,
)

HEARTBEAT_HZ = 50.0
"""Rate asked for the vehicle's HEARTBEAT (PX4 streams it at 1 Hz unless asked): its armed
flag and mode are judged on every one, so a third party's disarm or mode change is seen
within a period of this rate, not a second later."""
TELEMETRY_CONTROL = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
TELEMETRY_SLOW = (
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
)


@dataclass(frozen=True)
class IntervalRequest:
    """One message asked for at a rate; without an ``essential`` one the flight aborts."""

    message_id: int
    rate_hz: float
    essential: bool

    @property
    def name(self) -> str:
        """The message's name (its id when the dialect does not know it)."""
        known = mavlink.mavlink_map.get(self.message_id)
        return known.msgname if known is not None else str(self.message_id)


def message_intervals(
    config: FlightConfig, profile: AutopilotProfile, motor_outputs: bool
) -> list[IntervalRequest]:
    """The messages to ask for, in order: the control loop's telemetry and the setpoint echo
    at the control rate (the telemetry essential), the slow status, the heartbeat, and (``motor_outputs``, the attitude
    path identifying from them) the stack's motor-output reports."""
    # The motor path's echoes are the motor outputs and the attitude loop's target (which a
    # vehicle flying per-motor commands sends only for someone's attitude setpoint or its
    # own level hold), the attitude path's the target.
    echoes = (
        (mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET)
        if config.output == OUTPUT_MOTORS
        else (mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,)
    )
    out = [IntervalRequest(m, config.rate_hz, True) for m in TELEMETRY_CONTROL]
    out += [IntervalRequest(m, config.slow_telemetry_hz, False) for m in TELEMETRY_SLOW]
    # The echoes at the control rate: each is judged against the setpoint it shows, and one
    # proves the vehicle flies ours for a few periods only (see FollowMonitor). Non-essential:
    # a vehicle that does not echo is flown unchecked on this point.
    out += [IntervalRequest(m, config.rate_hz, False) for m in echoes]
    # Non-essential: a vehicle that keeps its 1 Hz heartbeat is judged at that rate.
    out.append(IntervalRequest(mavlink.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_HZ, False))
    if motor_outputs:
        # not essential: without them the attitude path identifies the mass only
        out += [
            IntervalRequest(m, config.motor_output_rate_hz, False)
            for m in motor_report_messages(config.motor_outputs, profile)
        ]
    return out


def motor_report_messages(source: str, profile: AutopilotProfile) -> tuple[int, ...]:
    """The stack's motor-output reports to ask for when ``source`` (auto, pwm or rpm) is
    wanted: all of them, or only the PWM ones, or only ESC_STATUS (none on a stack that
    has no such report: the flight then says so once and identifies the mass only)."""
    messages = profile.motor_report_messages
    if source == MOTOR_OUTPUTS_RPM:
        return tuple(m for m in messages if m == ESC_STATUS_ID)
    if source == MOTOR_OUTPUTS_PWM:
        return tuple(m for m in messages if m != ESC_STATUS_ID)
    return messages


class Commander:
    """Sends the flight's requests with its timeout and retries (wall clock)."""

    def __init__(self, link: Link, config: FlightConfig) -> None:
        self.link = link
        self.timeout_s = config.command_timeout_wall_s
        self.retries = config.command_retries

    def command(self, command: int, params: tuple[float, ...]) -> PendingCommand:
        """A COMMAND_LONG."""
        return self.link.start_command(
            command, params, timeout_s=self.timeout_s, retries=self.retries
        )

    def interval(self, request: IntervalRequest) -> PendingCommand:
        """A MAV_CMD_SET_MESSAGE_INTERVAL."""
        return self.link.set_message_interval(
            request.message_id, request.rate_hz, timeout_s=self.timeout_s, retries=self.retries
        )

    def read_param(self, name: str) -> PendingParam:
        """A PARAM_REQUEST_READ."""
        return self.link.start_param_read(name, timeout_s=self.timeout_s, retries=self.retries)

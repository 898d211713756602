"""The vehicle's motor-output reports (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

from companion import wire
from companion.esc_status import ESC_STATUS_ID

mavlink = mavutil.mavlink

US_PER_S = 1_000_000


MOTOR_COUNT = 4
"""The motors a report is read for (a quadrotor's)."""
MOTOR_REPORT_KINDS = {
    "ACTUATOR_OUTPUT_STATUS": "pwm",
    "SERVO_OUTPUT_RAW": "pwm",
    "ESC_STATUS": "rpm",
}
"""Each message with the mixer's outputs and what it carries: ``pwm`` (us) or ``rpm``
(ESC_STATUS: rotor speeds from ESC telemetry)."""
MOTOR_REPORT_TYPES = frozenset(MOTOR_REPORT_KINDS)
"""Messages with the mixer's outputs."""
_ESC_STATUS_UNKNOWN = f"UNKNOWN_{ESC_STATUS_ID}"
_ESC_STATUS_LAYOUTS = {wire.ESC_STATUS.id: wire.ESC_STATUS}


@dataclass(frozen=True)
class EscStatusMessage:
    """An ESC_STATUS decoded from its raw frame (the installed dialect lacks it), read the way
    pymavlink messages are: its sender, ``index`` of the first ESC, ``time_usec`` on the
    vehicle's clock and the four ESCs' ``rpm``."""

    src_system: int
    src_component: int
    index: int
    time_usec: int
    rpm: tuple[int, int, int, int]

    def get_type(self) -> str:
        """The message type name, as pymavlink messages say it."""
        return "ESC_STATUS"

    def get_srcSystem(self) -> int:  # pymavlink's spelling
        """The sender's system id."""
        return self.src_system

    def get_srcComponent(self) -> int:  # pymavlink's spelling
        """The sender's component id."""
        return self.src_component


def esc_status_message(frame: bytes | bytearray) -> EscStatusMessage | None:
    """The ESC_STATUS of a raw unsigned MAVLink 2 frame (exactly one frame); None for
    anything else or a bad checksum (decoded by :func:`companion.wire.decode_frame`)."""
    decoded = wire.decode_frame(frame, _ESC_STATUS_LAYOUTS)
    if decoded is None:
        return None
    _, system, component, fields = decoded
    # wire order: time_usec, rpm x4, voltage x4, current x4, index
    return EscStatusMessage(system, component, fields[13], fields[0], fields[1:5])


def esc_status_report(index: int, time_usec: int, rpm: Sequence[int]) -> MotorReport | None:
    """The report of an ESC_STATUS whose first ESC is ``index`` (of its ``rpm``, the first
    four are read); None for another batch of ESCs than 1-4 or no time."""
    if index != 0:
        return None
    return motor_report("ESC_STATUS", "rpm", time_usec, rpm[:MOTOR_COUNT])


def esc_status_from_frame(frame: bytes | bytearray) -> tuple[int, MotorReport] | None:
    """(source system, report) of a raw unsigned MAVLink 2 ESC_STATUS frame with ESCs 1-4;
    None for anything else or a bad checksum."""
    msg = esc_status_message(frame)
    report = None if msg is None else motor_report_from_message(msg, msg.get_type())
    return None if report is None else (msg.src_system, report)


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


def motor_report(
    message: str, kind: str, time_usec: int, values: Sequence[float]
) -> MotorReport | None:
    """The report of motors 1-4 (``values``, motor order) stamped ``time_usec`` on the
    vehicle's clock; None without a time or with a value that is not finite."""
    v1, v2, v3, v4 = values
    t_s = time_usec / US_PER_S
    # A sum is finite only when every term is.
    if t_s <= 0.0 or not math.isfinite(v1 + v2 + v3 + v4):
        return None
    return MotorReport(message, kind, t_s, (float(v1), float(v2), float(v3), float(v4)))


def actuator_output_report(fields: Sequence[Any]) -> MotorReport | None:
    """The report of an ACTUATOR_OUTPUT_STATUS in its wire-order fields (time_usec, active,
    actuator[32], as its unpacker gives them); None with fewer than four active outputs."""
    if fields[1] < MOTOR_COUNT:
        return None
    return motor_report("ACTUATOR_OUTPUT_STATUS", "pwm", fields[0], fields[2:6])


def motor_report_from_message(msg: Any, mtype: str) -> MotorReport | None:
    """The report a motor-output message carries; None for one that says nothing about
    motors 1-4 (fewer than four active outputs, another port or ESC batch, no time)."""
    if mtype == "ACTUATOR_OUTPUT_STATUS":
        return actuator_output_report((msg.time_usec, msg.active, *msg.actuator[:MOTOR_COUNT]))
    if mtype == "SERVO_OUTPUT_RAW":
        if msg.port != 0:
            return None
        servos = (msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw)
        return motor_report(mtype, "pwm", msg.time_usec, servos)
    return esc_status_report(msg.index, msg.time_usec, msg.rpm)

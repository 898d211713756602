"""The vehicle's motor-output reports (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

from companion.esc_status import ESC_STATUS_CRC_EXTRA, ESC_STATUS_ID, unpack_esc_status

mavlink = mavutil.mavlink

US_PER_S = 1_000_000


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

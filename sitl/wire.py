"""Fast MAVLink 2 framing for the lock-step hot path: byte-identical to pymavlink's.

The server sends ATTITUDE and LOCAL_POSITION_NED and receives HIL_ACTUATOR_CONTROLS or
SET_ATTITUDE_TARGET every control period; pymavlink's generic message objects cost tens of
microseconds per frame there. This module packs and unpacks those frames with precompiled
:class:`struct.Struct` objects taken from pymavlink's own message classes (so the field order
and CRC extra are pymavlink's, not re-typed), with the CRC-16/MCRF4XX of pymavlink's C helper
when it has one. Everything else goes through pymavlink unchanged.

The output of :func:`pack_frame` equals ``msg.pack(mav)`` byte for byte (trailing zero payload
bytes stripped as MAVLink 2 does, the link's current sequence number and ids), unsigned only.
:func:`unpack_setpoint` returns None for anything it does not handle exactly as pymavlink
would (MAVLink 1, signed frames, other ids, a bad CRC, a wrong length), so the caller falls
back to pymavlink's full parser and its error reporting.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion.esc_status import ESC_STATUS_CRC_EXTRA, ESC_STATUS_ID, ESC_STATUS_STRUCT

MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
HEADER_LEN = 10
CRC_LEN = 2
_HEADER = struct.Struct("<BBBBBBBHB")
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


def _crc_python(data: bytes, crc: int = 0xFFFF) -> int:
    for byte in data:
        tmp = byte ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


_MCRF4XX = getattr(mavlink, "mcrf4xx", None)


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum) of ``data``, initial value 0xFFFF."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(bytes(data), 0xFFFF))
    return _crc_python(bytes(data))


class MessageLayout:
    """A message's wire layout from pymavlink: id, CRC extra, payload struct (wire order)."""

    __slots__ = ("crc_extra", "extra_byte", "id", "id_high", "id_low", "size", "struct")

    def __init__(self, cls: type) -> None:
        self.id: int = cls.id  # type: ignore[attr-defined]
        self.crc_extra: int = cls.crc_extra  # type: ignore[attr-defined]
        self.extra_byte = bytes((self.crc_extra,))
        self.struct: struct.Struct = cls.unpacker  # type: ignore[attr-defined]
        self.size = self.struct.size
        self.id_low = self.id & 0xFFFF
        self.id_high = self.id >> 16


ATTITUDE = MessageLayout(mavlink.MAVLink_attitude_message)
LOCAL_POSITION_NED = MessageLayout(mavlink.MAVLink_local_position_ned_message)
HIL_ACTUATOR_CONTROLS = MessageLayout(mavlink.MAVLink_hil_actuator_controls_message)
SET_ATTITUDE_TARGET = MessageLayout(mavlink.MAVLink_set_attitude_target_message)


class _EscStatusDefinition:
    """PX4's ESC_STATUS as :class:`MessageLayout` reads a pymavlink class (the installed
    pymavlink's XML lacks it; the layout is :mod:`companion.esc_status`'s)."""

    id = ESC_STATUS_ID
    crc_extra = ESC_STATUS_CRC_EXTRA
    unpacker = ESC_STATUS_STRUCT


ESC_STATUS = MessageLayout(_EscStatusDefinition)


def pack_frame(mav: mavlink.MAVLink, layout: MessageLayout, payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame of ``payload`` (full length, wire order) from ``mav``.

    Equal to pymavlink's ``msg.pack(mav)``: ``mav``'s sequence number and ids, trailing zero
    bytes of the payload stripped (at least one byte kept). Like ``msg.pack`` it does not
    advance ``mav.seq``.
    """
    body = payload.rstrip(b"\x00") or payload[:1]
    frame = (
        _HEADER.pack(
            MAGIC_V2,
            len(body),
            0,
            0,
            mav.seq,
            mav.srcSystem,
            mav.srcComponent,
            layout.id_low,
            layout.id_high,
        )
        + body
    )
    data = frame[1:] + layout.extra_byte
    crc = _MCRF4XX(data, 0xFFFF) if _MCRF4XX is not None else _crc_python(data)
    return frame + crc.to_bytes(2, "little")


def can_pack_fast(mav: mavlink.MAVLink) -> bool:
    """True when ``mav`` sends unsigned MAVLink 2 (what :func:`pack_frame` produces)."""
    return not mav.signing.sign_outgoing and float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0


_SETPOINTS = {m.id: m for m in (HIL_ACTUATOR_CONTROLS, SET_ATTITUDE_TARGET)}


def unpack_setpoint(frame: bytes | bytearray) -> tuple[int, int, int, tuple] | None:
    """(message id, source system, source component, payload fields in wire order) of a
    valid unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS or SET_ATTITUDE_TARGET frame, else None.

    The fields are ``layout.struct.unpack`` of the payload, zero-padded to its full size as
    pymavlink does: HIL_ACTUATOR_CONTROLS (time_usec, flags, controls x16, mode);
    SET_ATTITUDE_TARGET (time_boot_ms, q x4, roll, pitch, yaw rates, thrust, target system,
    target component, type mask).
    """
    n = len(frame)
    if n < HEADER_LEN + CRC_LEN or frame[0] != MAGIC_V2 or frame[2] & _SIGNED:
        return None
    layout = _SETPOINTS.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
    if layout is None or frame[1] != n - HEADER_LEN - CRC_LEN:
        return None
    end = n - CRC_LEN
    data = bytes(frame[1:end]) + layout.extra_byte
    crc = _MCRF4XX(data, 0xFFFF) if _MCRF4XX is not None else _crc_python(data)
    if crc != frame[end] | (frame[end + 1] << 8):
        return None
    payload = bytes(frame[HEADER_LEN:end])
    if len(payload) < layout.size:
        payload += bytes(layout.size - len(payload))
    return layout.id, frame[5], frame[6], layout.struct.unpack(payload[: layout.size])

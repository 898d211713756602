"""MAVLink v2 framing shared by the companion and the SITL: checksum, encoder, decoder, scanner.

pymavlink parses byte by byte and builds an object per message: tens of microseconds per
message. The control loop's own traffic (ATTITUDE, LOCAL_POSITION_NED one way, the two
setpoints the other) is framed here with pymavlink's own precompiled payload structs and CRC
extras (taken from its message classes, not re-typed) and a C-speed CRC; every other message
still goes through pymavlink.

- :func:`x25_crc`: MAVLink's checksum.
- :class:`MessageLayout`: one message's id, CRC extra and payload struct (wire order).
- :class:`FrameEncoder`: unsigned MAVLink 2 frames of one message from one sender, byte for
  byte what pymavlink's ``msg.pack`` gives.
- :func:`decode_frame`: the fields of a valid unsigned MAVLink 2 frame of a known layout, or
  None for anything it does not handle exactly as pymavlink would (MAVLink 1, signed, another
  id, a bad CRC, a wrong length), so the caller falls back to pymavlink's parser.
- :func:`split_frames`: a datagram cut into candidate frames by their start bytes.
"""

from __future__ import annotations

import binascii
import os
import struct
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion.esc_status import ESC_STATUS_CRC_EXTRA, ESC_STATUS_ID, ESC_STATUS_STRUCT

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
V2_HEADER_LEN = 10
V2_CHECKSUM_LEN = 2
V2_SIGNATURE_LEN = 13
V1_HEADER_LEN = 6
INCOMPAT_SIGNED = 0x01
V2_MIN_FRAME_LEN = V2_HEADER_LEN + V2_CHECKSUM_LEN
"""An unsigned MAVLink 2 frame with an empty payload."""
CRC_INIT = 0xFFFF
_V2_HEADER = struct.Struct("<BBBBBBBHB")
"""The whole v2 header: magic, length, flags, flags, sequence, system, component, id."""
BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Each byte value with its bits in reverse order (the CRC's reflection table)."""


def reflected_crc_hqx(data: bytes) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, the reflected CCITT CRC with init 0xFFFF) through
    :func:`binascii.crc_hqx`.

    crc_hqx is the same polynomial unreflected: reflecting the input bytes and the result
    gives the reflected CRC at C speed.
    """
    crc = binascii.crc_hqx(bytes(data).translate(BIT_REVERSED), CRC_INIT)
    return (BIT_REVERSED[crc & 0xFF] << 8) | BIT_REVERSED[crc >> 8]


_MCRF4XX = getattr(mavlink, "mcrf4xx", None)
"""pymavlink's C checksum helper (about 3x faster than the crc_hqx route), when it has one."""


def _mcrf4xx_crc(data: bytes) -> int:
    return int(_MCRF4XX(bytes(data), CRC_INIT))  # type: ignore[misc]


x25_crc = _mcrf4xx_crc if _MCRF4XX is not None else reflected_crc_hqx
"""MAVLink's checksum (CRC-16/MCRF4XX, init 0xFFFF) of some bytes, at C speed."""


class MessageLayout:
    """A message's wire layout from a pymavlink class: id, CRC extra, payload struct."""

    __slots__ = ("crc_extra", "extra_byte", "id", "size", "struct")

    def __init__(self, cls: Any) -> None:
        self.id: int = int(cls.id)
        self.crc_extra: int = int(cls.crc_extra)
        self.extra_byte = bytes((self.crc_extra,))
        self.struct: struct.Struct = cls.unpacker
        self.size = self.struct.size


class _EscStatusDefinition:
    """PX4's ESC_STATUS as :class:`MessageLayout` reads a pymavlink class (the installed
    pymavlink's XML lacks it; the layout is :mod:`companion.esc_status`'s)."""

    id = ESC_STATUS_ID
    crc_extra = ESC_STATUS_CRC_EXTRA
    unpacker = ESC_STATUS_STRUCT


ATTITUDE = MessageLayout(mavlink.MAVLink_attitude_message)
LOCAL_POSITION_NED = MessageLayout(mavlink.MAVLink_local_position_ned_message)
HIL_ACTUATOR_CONTROLS = MessageLayout(mavlink.MAVLink_hil_actuator_controls_message)
SET_ATTITUDE_TARGET = MessageLayout(mavlink.MAVLink_set_attitude_target_message)
ESC_STATUS = MessageLayout(_EscStatusDefinition)


class FrameEncoder:
    """Unsigned MAVLink 2 frames of one message type from one sender, byte for byte what
    pymavlink's ``msg.pack`` gives (trailing zero payload bytes stripped, at least one kept).

    ``msg_class`` is a pymavlink message class (or anything with its ``id``, ``crc_extra`` and
    ``unpacker``); ``fields`` go in the wire order of its ``unpacker`` (largest types first).
    """

    __slots__ = ("_component_id", "_extra", "_id_high", "_id_low", "_payload", "_system_id")

    def __init__(self, msg_class: Any, system_id: int, component_id: int) -> None:
        layout = msg_class if isinstance(msg_class, MessageLayout) else MessageLayout(msg_class)
        self._payload = layout.struct
        self._extra = layout.extra_byte
        self._id_low = layout.id & 0xFFFF
        self._id_high = layout.id >> 16
        self._system_id = system_id
        self._component_id = component_id

    def payload(self, *fields: Any) -> bytes:
        """The full-length payload of ``fields`` (wire order)."""
        return self._payload.pack(*fields)

    def frame(self, seq: int, *fields: Any) -> bytes:
        """The frame with sequence number ``seq`` carrying ``fields``."""
        return self.frame_payload(seq, self._payload.pack(*fields))

    def frame_payload(self, seq: int, payload: bytes) -> bytes:
        """The frame with sequence number ``seq`` carrying ``payload`` (full length)."""
        body = payload.rstrip(b"\0") or payload[:1]
        header = _V2_HEADER.pack(
            MAGIC_V2,
            len(body),
            0,
            0,
            seq,
            self._system_id,
            self._component_id,
            self._id_low,
            self._id_high,
        )
        frame = header + body
        return frame + x25_crc(frame[1:] + self._extra).to_bytes(V2_CHECKSUM_LEN, "little")


def can_frame_fast(mav: Any) -> bool:
    """True when pymavlink's ``mav`` sends unsigned MAVLink 2 (what :class:`FrameEncoder`
    produces)."""
    return not mav.signing.sign_outgoing and float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0


def decode_frame(
    frame: bytes | bytearray, layouts: dict[int, MessageLayout]
) -> tuple[MessageLayout, int, int, tuple] | None:
    """(layout, source system, source component, payload fields in wire order) of a valid
    unsigned MAVLink 2 frame (exactly ``frame``, nothing after it) whose id is in
    ``layouts``; else None.

    The fields are ``layout.struct.unpack`` of the payload zero-padded to its full size, as
    pymavlink does for the trailing zeros MAVLink 2 strips.
    """
    n = len(frame)
    if n < V2_MIN_FRAME_LEN or frame[0] != MAGIC_V2 or frame[2] & INCOMPAT_SIGNED:
        return None
    layout = layouts.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
    if layout is None or frame[1] != n - V2_MIN_FRAME_LEN:
        return None
    end = n - V2_CHECKSUM_LEN
    if x25_crc(bytes(frame[1:end]) + layout.extra_byte) != frame[end] | (frame[end + 1] << 8):
        return None
    payload = bytes(frame[V2_HEADER_LEN:end])
    if len(payload) < layout.size:
        payload += bytes(layout.size - len(payload))
    return layout, frame[5], frame[6], layout.struct.unpack(payload[: layout.size])


def frame_size(data: bytes, start: int) -> int:
    """Length of the MAVLink frame starting at ``data[start]`` (a magic byte), from its header;
    0 when the header itself is cut."""
    magic = data[start]
    if magic == MAGIC_V2:
        if start + 3 > len(data):
            return 0
        signed = V2_SIGNATURE_LEN if data[start + 2] & INCOMPAT_SIGNED else 0
        return V2_HEADER_LEN + data[start + 1] + V2_CHECKSUM_LEN + signed
    if start + 2 > len(data):
        return 0
    return V1_HEADER_LEN + data[start + 1] + V2_CHECKSUM_LEN


def next_magic(data: bytes, start: int) -> int:
    """Index of the next v1 or v2 start byte at or after ``start``; -1 when none."""
    v2 = data.find(MAGIC_V2, start)
    v1 = data.find(MAGIC_V1, start)
    if v1 < 0:
        return v2
    if v2 < 0:
        return v1
    return min(v1, v2)


def scan_frames(data: bytes) -> tuple[list[bytearray], int]:
    """Cut a datagram into candidate MAVLink frames (v1 or v2 by their start byte).

    Returns the frames (CRC not yet checked) and the number of bytes that could not be part
    of any frame (garbage before a start byte, a truncated tail).
    """
    n = len(data)
    frames_out: list[bytearray] = []
    garbage = 0
    i = 0
    while i < n:
        magic = data[i]
        if magic != MAGIC_V2 and magic != MAGIC_V1:
            nxt = next_magic(data, i + 1)
            if nxt < 0:
                nxt = n
            garbage += nxt - i
            i = nxt
            continue
        size = frame_size(data, i)
        if size == 0 or i + size > n:
            garbage += n - i
            break
        frames_out.append(bytearray(data[i : i + size]))
        i += size
    return frames_out, garbage


def split_frames(data: bytes) -> tuple[list[bytearray], int]:
    """:func:`scan_frames`, with the usual datagram (one whole unsigned MAVLink 2 frame)
    taken without the scan."""
    n = len(data)
    if (
        n >= V2_MIN_FRAME_LEN
        and data[0] == MAGIC_V2
        and not data[2] & INCOMPAT_SIGNED
        and n == V2_MIN_FRAME_LEN + data[1]
    ):
        return [bytearray(data)], 0
    return scan_frames(data)


@dataclass(frozen=True)
class FastFrame:
    """A message handled on the fast path (no pymavlink object): its type and sender."""

    mtype: str
    src_system: int
    src_component: int

    def get_type(self) -> str:
        """The message type name, as pymavlink messages say it."""
        return self.mtype

    def get_srcSystem(self) -> int:  # pymavlink's spelling
        """The sender's system id."""
        return self.src_system

    def get_srcComponent(self) -> int:  # pymavlink's spelling
        """The sender's component id."""
        return self.src_component

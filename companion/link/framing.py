"""Fast MAVLink v2 framing of the control loop's own traffic."""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

mavlink = mavutil.mavlink

# ----- fast MAVLink v2 framing ---------------------------------------------------------
# pymavlink parses byte by byte and builds an object per message: tens of microseconds per
# message. The control loop's own traffic (ATTITUDE, LOCAL_POSITION_NED in; the two
# setpoints out) is framed here with precompiled structs and a C-speed CRC instead; every
# other message still goes through pymavlink.

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
V2_HEADER_LEN = 10
V2_CHECKSUM_LEN = 2
V2_SIGNATURE_LEN = 13
V1_HEADER_LEN = 6
INCOMPAT_SIGNED = 0x01
_V2_START = struct.Struct("<BBBB")
"""The v2 header after the start byte up to the sender: length, flags, flags, sequence."""
_CRC16 = struct.Struct("<H")
_BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data: bytes) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, the reflected CCITT CRC with init 0xFFFF).

    binascii's crc_hqx is the same polynomial unreflected: reflecting the input bytes and
    the result gives the reflected CRC at C speed.
    """
    crc = binascii.crc_hqx(data.translate(_BIT_REVERSED), 0xFFFF)
    return (_BIT_REVERSED[crc & 0xFF] << 8) | _BIT_REVERSED[crc >> 8]


class FrameEncoder:
    """Unsigned MAVLink v2 frames of one message type, byte for byte what pymavlink packs.

    ``fields`` go in the wire order of pymavlink's ``unpacker`` (largest types first).
    """

    def __init__(self, msg_class: Any, system_id: int, component_id: int) -> None:
        self._payload = msg_class.unpacker
        self._crc_extra = bytes([msg_class.crc_extra])
        msg_id = int(msg_class.id)
        self._tail = bytes(
            (system_id, component_id, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16)
        )

    def frame(self, seq: int, *fields: Any) -> bytes:
        """The frame with sequence number ``seq`` carrying ``fields``."""
        # MAVLink 2 drops trailing zero bytes of the payload (keeping at least one).
        payload = self._payload.pack(*fields).rstrip(b"\0") or b"\0"
        body = _V2_START.pack(len(payload), 0, 0, seq) + self._tail + payload
        crc = binascii.crc_hqx((body + self._crc_extra).translate(_BIT_REVERSED), 0xFFFF)
        # The reflected CRC, little-endian: each byte of the unreflected one, bit-reversed.
        return b"\xfd" + body + bytes((_BIT_REVERSED[crc >> 8], _BIT_REVERSED[crc & 0xFF]))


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

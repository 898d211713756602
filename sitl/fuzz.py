"""Fuzzed MAVLink input: random bytes, truncated frames, bad CRCs, forged signatures and valid
frames of every message the SITL (and the companion) handles, with mutated fields.

Pure: no sockets, no clocks. Every choice comes from a :class:`Choices` source, so one
generator serves the seeded benchmark (:class:`RngChoices` over a numpy Generator) and the
hypothesis tests (which implement the same three methods with ``data.draw``).

Fields are mutated within their wire type (a uint8 stays 0..255, a float is any float32,
NaN and infinities included), so every frame packs; what is mutated is the meaning:
target ids, commands and their parameters, parameter names and values, type masks, message
ids and intervals (3e9 us included), TIMESYNC stamps.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl import fc as fcm

PACKET_KINDS = (
    "random_bytes",
    "truncated",
    "bad_crc",
    "valid",
    "glued",
    "mavlink1",
    "forged_signature",
)
"""What :func:`fuzz_packet` makes, in the order its kind index counts."""

SITL_MESSAGES = (
    "HIL_ACTUATOR_CONTROLS",
    "SET_ATTITUDE_TARGET",
    "COMMAND_LONG",
    "COMMAND_INT",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "TIMESYNC",
    "HEARTBEAT",
)
"""Every message sitl.server handles."""
COMPANION_MESSAGES = (
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "ODOMETRY",
    "HIGHRES_IMU",
    "COMMAND_ACK",
    "PARAM_VALUE",
    "STATUSTEXT",
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "AUTOPILOT_VERSION",
    "MESSAGE_INTERVAL",
    "ATTITUDE_TARGET",
)
"""Telemetry a companion reads (sent to its port, these would be a vehicle's)."""
FUZZED_MESSAGES = SITL_MESSAGES + COMPANION_MESSAGES

COMMANDS = (
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
)
"""The commands sitl.server executes (others get UNSUPPORTED)."""

SPECIAL_FLOATS = (
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    6.0,
    4.0,
    30.0,
    148.0,
    21196.0,
    3e9,
    -3e9,
    2.0**31,
    1e38,
    -1e38,
    1e-45,
    math.nan,
    math.inf,
    -math.inf,
)
"""Values a float field is often set to: modes, message ids, the force-disarm code, an
interval beyond int32, the float32 extremes, NaN and the infinities."""

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_FLOAT_TYPES = ("float", "double")
_PARAM_NAMES = tuple(sorted(fcm.PARAM_SPECS))
MAX_RANDOM_BYTES = 280
SIGNING_KEY_BYTES = 32
MAX_SIGNING_TIMESTAMP = 2**48 - 1


class Choices(Protocol):
    """Where a fuzzed packet's choices come from."""

    def integer(self, lo: int, hi: int) -> int:
        """An integer in [lo, hi]."""
        ...

    def real(self) -> float:
        """Any float32 value, NaN and the infinities included."""
        ...

    def raw(self, n: int) -> bytes:
        """``n`` arbitrary bytes."""
        ...


class RngChoices:
    """:class:`Choices` from a numpy Generator (the seeded benchmark).

    Draws come in blocks (one Generator call per :data:`BLOCK` uniforms): a fuzzed packet
    takes dozens of choices, and a Generator call per choice would cost more than the rest.
    """

    BLOCK = 4096

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._uniforms: list[float] = []
        self._normals: list[float] = []

    def _uniform(self) -> float:
        if not self._uniforms:
            self._uniforms = self.rng.random(self.BLOCK).tolist()
        return self._uniforms.pop()

    def integer(self, lo: int, hi: int) -> int:
        span = hi - lo + 1
        if span <= 2**52:
            return lo + min(int(self._uniform() * span), span - 1)
        # beyond a double's exact integers (64-bit fields): from raw bytes
        return lo + int.from_bytes(self.rng.bytes(8), "little") % span

    def real(self) -> float:
        if self._uniform() < 0.5:
            return SPECIAL_FLOATS[self.integer(0, len(SPECIAL_FLOATS) - 1)]
        if not self._normals:
            self._normals = self.rng.standard_normal(self.BLOCK).tolist()
        scale = 10.0 ** self.integer(-3, 11)
        return float(np.float32(self._normals.pop() * scale))

    def raw(self, n: int) -> bytes:
        return self.rng.bytes(n)


class ByteChoices:
    """:class:`Choices` read from a byte string, a fuzzer's raw input (hypothesis draws one
    ``binary`` per example, which it generates and shrinks fast); past its end every choice
    is the lowest."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def _take(self, n: int) -> bytes:
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out + bytes(n - len(out))

    def integer(self, lo: int, hi: int) -> int:
        span = hi - lo + 1
        width = max(1, (span - 1).bit_length() + 7 >> 3)
        return lo + int.from_bytes(self._take(width), "little") % span

    def real(self) -> float:
        k = self._take(1)[0]
        if k < len(SPECIAL_FLOATS):
            return SPECIAL_FLOATS[k]
        # any float32 bit pattern: NaNs with payloads, infinities, subnormals
        return float(np.frombuffer(self._take(4), dtype="<f4")[0])

    def raw(self, n: int) -> bytes:
        return self._take(n)


def _pick(choices: Choices, options: Sequence[Any]) -> Any:
    return options[choices.integer(0, len(options) - 1)]


_TARGETS = (1, 1, 1, 0)
"""Target ids: mostly the vehicle's (so the handlers run), else broadcast, or (one in five)
anything."""
_BOUNDARY_SHARE = 4
"""Of six integer values, four are boundaries (lo, hi, 0, 1), two anything in range."""


def _int_value(choices: Choices, ftype: str, name: str) -> int:
    lo, hi = _INT_RANGES[ftype]
    if name in ("target_system", "target_component"):
        k = choices.integer(0, len(_TARGETS))
        return _TARGETS[k] if k < len(_TARGETS) else choices.integer(lo, hi)
    if name == "command":
        k = choices.integer(0, 2 * len(COMMANDS))
        return COMMANDS[k // 2] if k < 2 * len(COMMANDS) else choices.integer(lo, hi)
    k = choices.integer(0, _BOUNDARY_SHARE + 1)
    return (lo, hi, 0, 1)[k] if k < _BOUNDARY_SHARE else choices.integer(lo, hi)


def _field_value(choices: Choices, ftype: str, length: int, name: str) -> Any:
    if ftype == "char":
        if name == "param_id" and choices.integer(0, 1):
            return _pick(choices, _PARAM_NAMES).encode()
        return choices.raw(choices.integer(0, max(length, 1)))
    if length:
        return [_field_value(choices, ftype, 0, name) for _ in range(length)]
    if ftype in _FLOAT_TYPES:
        return choices.real()
    return _int_value(choices, ftype, name)


def mutated_message(choices: Choices, names: Sequence[str] = FUZZED_MESSAGES) -> Any:
    """A message of one of ``names`` (MAVLink message names) with every field mutated."""
    name = _pick(choices, names)
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    values = []
    for field, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = cls.array_lengths[cls.ordered_fieldnames.index(field)]
        values.append(_field_value(choices, ftype, length, field))
    return cls(*values)


def _valid_frame(
    choices: Choices, mav: mavlink.MAVLink, sources: Sequence[int], names: Sequence[str]
) -> bytes:
    mav.srcSystem = _pick(choices, sources)
    mav.srcComponent = choices.integer(0, 255)
    mav.seq = choices.integer(0, 255)
    return bytes(mutated_message(choices, names).pack(mav))


def fuzz_packet(
    choices: Choices,
    mav: mavlink.MAVLink,
    sources: Sequence[int],
    names: Sequence[str] = FUZZED_MESSAGES,
) -> tuple[str, bytes]:
    """(kind, datagram): one fuzzed UDP datagram (see :data:`PACKET_KINDS`).

    Args:
        choices: where every choice comes from.
        mav: an unsigned pymavlink MAVLink used to frame (its ids and sequence are set).
        sources: the source system ids the frames claim.
        names: the messages valid frames carry.
    """
    kind = PACKET_KINDS[choices.integer(0, len(PACKET_KINDS) - 1)]
    if kind == "random_bytes":
        return kind, choices.raw(choices.integer(1, MAX_RANDOM_BYTES))
    frame = _valid_frame(choices, mav, sources, names)
    if kind == "truncated":
        return kind, frame[: choices.integer(1, len(frame) - 1)]
    if kind == "bad_crc":
        # one byte changed anywhere after the magic: CRC-16 catches every such change
        damaged = bytearray(frame)
        damaged[choices.integer(1, len(frame) - 1)] ^= choices.integer(1, 255)
        return kind, bytes(damaged)
    if kind == "glued":
        second = _valid_frame(choices, mav, sources, names)
        return kind, frame + choices.raw(choices.integer(0, 16)) + second
    if kind == "mavlink1":
        msg = mutated_message(choices, names)
        if msg.id > 255:
            return "valid", frame  # no MAVLink 1 frame for ids above 255
        return kind, bytes(msg.pack(mav, force_mavlink1=True))
    if kind == "forged_signature":
        return kind, _forged_frame(choices, mav, sources, names)
    return kind, frame


def _forged_frame(
    choices: Choices, mav: mavlink.MAVLink, sources: Sequence[int], names: Sequence[str]
) -> bytes:
    """A well-formed signed frame (CRC right) signed with a random key and timestamp."""
    signing = mav.signing
    signing.secret_key = choices.raw(SIGNING_KEY_BYTES)
    signing.link_id = choices.integer(0, 255)
    signing.timestamp = choices.integer(0, MAX_SIGNING_TIMESTAMP)
    signing.sign_outgoing = True
    try:
        return _valid_frame(choices, mav, sources, names)
    finally:
        signing.secret_key = None
        signing.sign_outgoing = False

"""sitl.wire: the fast MAVLink 2 framing equals pymavlink's byte for byte."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sitl import wire

floats32 = st.floats(width=32, allow_nan=False)
any_floats32 = st.floats(width=32)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
u8 = st.integers(0, 255)


def _sender(seq: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    return mav


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(any_floats32, min_size=6, max_size=6), u8)
def test_pack_frame_equals_pymavlink_for_attitude(t_ms: int, values: list[float], seq: int) -> None:
    mav = _sender(seq)
    expected = mav.attitude_encode(t_ms, *values).pack(mav)
    payload = wire.ATTITUDE.struct.pack(t_ms, *values)
    assert wire.pack_frame(mav, wire.ATTITUDE, payload) == expected


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(floats32, min_size=6, max_size=6))
def test_pack_frame_equals_pymavlink_for_local_position(t_ms: int, values: list[float]) -> None:
    mav = _sender()
    expected = mav.local_position_ned_encode(t_ms, *values).pack(mav)
    payload = wire.LOCAL_POSITION_NED.struct.pack(t_ms, *values)
    assert wire.pack_frame(mav, wire.LOCAL_POSITION_NED, payload) == expected


def test_pack_frame_strips_trailing_zeros_like_pymavlink() -> None:
    mav = _sender()
    for values in ([0.0] * 6, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]):
        expected = mav.attitude_encode(0, *values).pack(mav)
        got = wire.pack_frame(mav, wire.ATTITUDE, wire.ATTITUDE.struct.pack(0, *values))
        assert got == expected
    assert len(wire.pack_frame(mav, wire.ATTITUDE, bytes(28))) == 10 + 1 + 2


def test_crc16_matches_pymavlink_x25() -> None:
    data = bytes(range(256)) * 3
    assert wire.crc16(data) == mavlink.x25crc(data).crc
    assert wire._crc_python(data) == mavlink.x25crc(data).crc


def _client() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


@settings(max_examples=60, deadline=None)
@given(u64, st.lists(any_floats32, min_size=16, max_size=16), u8, u64)
def test_unpack_setpoint_equals_pymavlink_for_actuator_controls(
    t_us: int, controls: list[float], mode: int, flags: int
) -> None:
    cli = _client()
    frame = cli.hil_actuator_controls_encode(t_us, controls, mode, flags).pack(cli)
    ref = mavlink.MAVLink(None).decode(bytearray(frame))
    msg_id, sysid, compid, f = wire.unpack_setpoint(frame)  # type: ignore[misc]
    assert (msg_id, sysid, compid) == (mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 255, 190)
    assert (f[0], f[1], f[18]) == (ref.time_usec, ref.flags, ref.mode)
    assert [repr(v) for v in f[2:18]] == [repr(v) for v in ref.controls]


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(any_floats32, min_size=8, max_size=8), u8, u8, u8)
def test_unpack_setpoint_equals_pymavlink_for_attitude_target(
    t_ms: int, values: list[float], tsys: int, tcomp: int, mask: int
) -> None:
    cli = _client()
    q, rates, thrust = values[:4], values[4:7], values[7]
    frame = cli.set_attitude_target_encode(t_ms, tsys, tcomp, mask, q, *rates, thrust).pack(cli)
    ref = mavlink.MAVLink(None).decode(bytearray(frame))
    msg_id, _, _, f = wire.unpack_setpoint(bytearray(frame))  # type: ignore[misc]
    assert msg_id == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
    got = (f[0], list(f[1:5]), f[5], f[6], f[7], f[8], f[9], f[10], f[11])
    want = (
        ref.time_boot_ms,
        list(ref.q),
        ref.body_roll_rate,
        ref.body_pitch_rate,
        ref.body_yaw_rate,
        ref.thrust,
        ref.target_system,
        ref.target_component,
        ref.type_mask,
    )
    assert repr(got) == repr(want)


def _hover_frame() -> bytes:
    cli = _client()
    return cli.hil_actuator_controls_encode(1, [0.5] * 4 + [0.0] * 12, 128, 1).pack(cli)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda b: b[:-1] + bytes([b[-1] ^ 0x01]),  # bad CRC
        lambda b: b[:-3] + b[-2:],  # length disagrees with the header
        lambda b: b[:2] + bytes([b[2] | mavlink.MAVLINK_IFLAG_SIGNED]) + b[3:],  # signed
        lambda b: b"\xfe" + b[1:],  # not MAVLink 2
        lambda b: b[:5],  # truncated
    ],
)
def test_unpack_setpoint_leaves_anything_unusual_to_pymavlink(mutate) -> None:
    assert wire.unpack_setpoint(_hover_frame()) is not None
    assert wire.unpack_setpoint(mutate(_hover_frame())) is None


def test_unpack_setpoint_ignores_other_messages() -> None:
    cli = _client()
    frame = cli.heartbeat_encode(18, 8, 0, 0, 0).pack(cli)
    assert wire.unpack_setpoint(frame) is None

"""companion.wire: the fast MAVLink 2 framing equals pymavlink's byte for byte."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from companion import wire

floats32 = st.floats(width=32, allow_nan=False)
any_floats32 = st.floats(width=32)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
u8 = st.integers(0, 255)


def _sender(seq: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    return mav


def _pack(mav: mavlink.MAVLink, layout: wire.MessageLayout, payload: bytes) -> bytes:
    return wire.FrameEncoder(layout, mav.srcSystem, mav.srcComponent).frame_payload(
        mav.seq, payload
    )


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(any_floats32, min_size=6, max_size=6), u8)
def test_frame_payload_equals_pymavlink_for_attitude(
    t_ms: int, values: list[float], seq: int
) -> None:
    mav = _sender(seq)
    expected = mav.attitude_encode(t_ms, *values).pack(mav)
    payload = wire.ATTITUDE.struct.pack(t_ms, *values)
    assert _pack(mav, wire.ATTITUDE, payload) == expected


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(floats32, min_size=6, max_size=6))
def test_frame_payload_equals_pymavlink_for_local_position(t_ms: int, values: list[float]) -> None:
    mav = _sender()
    expected = mav.local_position_ned_encode(t_ms, *values).pack(mav)
    payload = wire.LOCAL_POSITION_NED.struct.pack(t_ms, *values)
    assert _pack(mav, wire.LOCAL_POSITION_NED, payload) == expected


def test_frame_payload_strips_trailing_zeros_like_pymavlink() -> None:
    mav = _sender()
    for values in ([0.0] * 6, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]):
        expected = mav.attitude_encode(0, *values).pack(mav)
        got = _pack(mav, wire.ATTITUDE, wire.ATTITUDE.struct.pack(0, *values))
        assert got == expected
    assert len(_pack(mav, wire.ATTITUDE, bytes(28))) == 10 + 1 + 2


def test_x25_crc_matches_pymavlink_x25() -> None:
    data = bytes(range(256)) * 3
    assert wire.x25_crc(data) == mavlink.x25crc(data).crc


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_both_crc_routes_are_pymavlinks_checksum(data: bytes) -> None:
    assert wire.reflected_crc_hqx(data) == mavlink.x25crc(data).crc
    assert wire.x25_crc(data) == mavlink.x25crc(data).crc


SETPOINTS = {m.id: m for m in (wire.HIL_ACTUATOR_CONTROLS, wire.SET_ATTITUDE_TARGET)}


def _setpoint(frame: bytes | bytearray) -> tuple[int, int, int, tuple] | None:
    decoded = wire.decode_frame(frame, SETPOINTS)
    if decoded is None:
        return None
    layout, sysid, compid, fields = decoded
    return layout.id, sysid, compid, fields


def _client() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


@settings(max_examples=60, deadline=None)
@given(u64, st.lists(any_floats32, min_size=16, max_size=16), u8, u64)
def test_decode_frame_equals_pymavlink_for_actuator_controls(
    t_us: int, controls: list[float], mode: int, flags: int
) -> None:
    cli = _client()
    frame = cli.hil_actuator_controls_encode(t_us, controls, mode, flags).pack(cli)
    ref = mavlink.MAVLink(None).decode(bytearray(frame))
    msg_id, sysid, compid, f = _setpoint(frame)  # type: ignore[misc]
    assert (msg_id, sysid, compid) == (mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 255, 190)
    assert (f[0], f[1], f[18]) == (ref.time_usec, ref.flags, ref.mode)
    assert [repr(v) for v in f[2:18]] == [repr(v) for v in ref.controls]


@settings(max_examples=60, deadline=None)
@given(u32, st.lists(any_floats32, min_size=8, max_size=8), u8, u8, u8)
def test_decode_frame_equals_pymavlink_for_attitude_target(
    t_ms: int, values: list[float], tsys: int, tcomp: int, mask: int
) -> None:
    cli = _client()
    q, rates, thrust = values[:4], values[4:7], values[7]
    frame = cli.set_attitude_target_encode(t_ms, tsys, tcomp, mask, q, *rates, thrust).pack(cli)
    ref = mavlink.MAVLink(None).decode(bytearray(frame))
    msg_id, _, _, f = _setpoint(bytearray(frame))  # type: ignore[misc]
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
def test_decode_frame_leaves_anything_unusual_to_pymavlink(mutate) -> None:
    assert _setpoint(_hover_frame()) is not None
    assert _setpoint(mutate(_hover_frame())) is None


def test_decode_frame_ignores_other_messages() -> None:
    cli = _client()
    frame = cli.heartbeat_encode(18, 8, 0, 0, 0).pack(cli)
    assert _setpoint(frame) is None


def _pymavlink_frame(msg, seq, system=1, component=191):
    mav = mavlink.MAVLink(None, system, component)
    mav.seq = seq
    return msg.pack(mav)


@settings(max_examples=50, deadline=None)
@given(
    st.integers(0, 255),
    st.integers(0, 2**63),
    st.lists(st.floats(0.0, 1.0, width=32), min_size=4, max_size=4),
    st.booleans(),
)
def test_fast_actuator_frames_are_byte_identical_to_pymavlink(seq, time_us, cmds, armed):
    # Trailing zero commands exercise MAVLink 2's payload trimming.
    mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    encoder = wire.FrameEncoder(mavlink.MAVLink_hil_actuator_controls_message, 1, 191)
    controls = cmds + [0.0] * 12
    ours = encoder.frame(seq, time_us, 1, *controls, mode)
    theirs = _pymavlink_frame(
        mavlink.MAVLink_hil_actuator_controls_message(time_us, controls, mode, 1), seq
    )
    assert ours == theirs


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 255), st.lists(st.floats(-1.0, 1.0, width=32), min_size=8, max_size=8))
def test_fast_attitude_target_frames_are_byte_identical_to_pymavlink(seq, v):
    encoder = wire.FrameEncoder(mavlink.MAVLink_set_attitude_target_message, 1, 191)
    ours = encoder.frame(seq, 1234, *v[:4], *v[4:7], abs(v[7]), 1, 1, 0)
    msg = mavlink.MAVLink_set_attitude_target_message(1234, 1, 1, 0, v[:4], *v[4:7], abs(v[7]))
    assert ours == _pymavlink_frame(msg, seq)


def test_x25_crc_is_mavlinks_checksum():
    from pymavlink.generator.mavcrc import x25crc

    for data in (b"", b"\x00", b"123456789", bytes(range(256))):
        assert wire.x25_crc(data) == x25crc(data).crc


def test_split_frames_separates_glued_frames_and_counts_garbage():
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    a = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    b = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    frames, garbage = wire.split_frames(b"xyz" + a + b"\x00\x01" + b + a[:5])
    assert [bytes(f) for f in frames] == [a, b]
    assert garbage == 3 + 2 + 5


def _frames(data: st.DataObject) -> bytes:
    """A datagram of whole frames (unsigned, signed, v1), garbage and a possibly cut tail."""
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    parts = []
    for kind in data.draw(st.lists(st.sampled_from("hcsvg"), max_size=5)):
        if kind == "h":
            parts.append(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
        elif kind == "c":
            parts.append(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
        elif kind == "s":  # a signed-looking v2 frame: the flag adds the signature block
            frame = bytearray(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
            frame[2] |= wire.INCOMPAT_SIGNED
            parts.append(bytes(frame) + bytes(wire.V2_SIGNATURE_LEN))
        elif kind == "v":
            parts.append(b"\xfe\x09" + bytes(15))
        else:
            parts.append(data.draw(st.binary(max_size=20)))
    datagram = b"".join(parts)
    return datagram[: data.draw(st.integers(0, len(datagram)))]


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_split_frames_fast_path_equals_the_scan(data: st.DataObject) -> None:
    datagram = _frames(data)
    assert wire.split_frames(datagram) == wire.scan_frames(datagram)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_scan_frames_accounts_for_every_byte(data: st.DataObject) -> None:
    datagram = _frames(data)
    frames, garbage = wire.scan_frames(datagram)
    assert sum(len(f) for f in frames) + garbage == len(datagram)
    assert all(f[0] in (wire.MAGIC_V1, wire.MAGIC_V2) for f in frames)

"""bench.board_info: what VER says of the rig, and the host's verdict on it."""

import pytest

from bench import protocol as p
from bench.board_info import BoardInfo, board_info_from_reply
from bench.errors import HandshakeError

VER = p.Version(p.PROTOCOL_VERSION, "rig-1.2", motors=4, sensors_per_motor=2, r_m_ohm=10000,
                adc_max=1023, fields="RV")  # fmt: skip


def test_a_ver_reply_becomes_the_board_info_with_every_field_kept():
    info = board_info_from_reply(VER)
    assert isinstance(info, BoardInfo)
    assert (info.firmware, info.motors, info.r_m_ohm, info.fields) == ("rig-1.2", 4, 10000, "RV")


def test_the_sensors_of_a_motor_follow_motor_after_motor():
    info = board_info_from_reply(VER)
    assert info.sensor_count == 8
    assert list(info.sensors_of(1)) == [0, 1]
    assert list(info.sensors_of(4)) == [6, 7]
    # together they cover every sensor once
    assert sorted(i for m in range(1, 5) for i in info.sensors_of(m)) == list(range(8))


def test_a_refusal_another_version_or_another_message_is_a_handshake_error():
    with pytest.raises(HandshakeError, match=r"board refused HELLO,.*: VERSION too old"):
        board_info_from_reply(p.Err("VERSION", "too old"))
    other = p.Version(p.PROTOCOL_VERSION + 1, "x", 1, 1, 0, 1023)
    with pytest.raises(HandshakeError, match=f"speaks protocol {p.PROTOCOL_VERSION + 1}"):
        board_info_from_reply(other)
    with pytest.raises(HandshakeError, match="answered HELLO with Ack, not VER"):
        board_info_from_reply(p.Ack("HELLO"))

"""sitl.fc.modes: PX4's custom-mode encoding and the replies."""

from __future__ import annotations

from sitl import fc as fcm
from sitl.fc import FlightMode, Result


def test_custom_mode_uses_px4_encoding_and_round_trips():
    assert fcm.OFFBOARD.custom_mode == 6 << 16
    assert fcm.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert fcm.LAND.custom_mode == (4 << 16) | (6 << 24)
    assert fcm.POSCTL.custom_mode == 3 << 16
    for mode in fcm.SUPPORTED_MODES:
        assert FlightMode.from_custom_mode(mode.custom_mode) == mode
    assert fcm.HOLD.name == "AUTO.LOITER"


def test_a_reply_is_accepted_only_with_the_accepted_result():
    assert fcm.ACCEPTED.accepted
    for result in Result:
        assert fcm.Reply(result, "why").accepted == (result == Result.ACCEPTED)

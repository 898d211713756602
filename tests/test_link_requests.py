"""The link's command and parameter handshakes against a scripted pymavlink peer on loopback
UDP: acknowledgements, refusals, resends, timeouts, reads and writes by name."""

import math
import os
import threading

os.environ.setdefault("MAVLINK20", "1")

import pytest
from link_peer import FakeClock, connected, recv_type
from pymavlink import mavutil

from companion.link import (
    CommandDeniedError,
    CommandFailedError,
    CommandTimeoutError,
    CommandUnsupportedError,
    ParamMismatchError,
    ParamTimeoutError,
)

mavlink = mavutil.mavlink


def test_accepted_command_settles_and_unused_params_travel_as_nan(peer):
    link = connected(peer)
    pending = link.start_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    cmd = recv_type(peer, "COMMAND_LONG")
    assert cmd.command == 400 and cmd.param1 == 1 and math.isnan(cmd.param2)
    assert (cmd.target_system, cmd.target_component) == (1, 1)
    peer.mav.command_ack_send(400, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
    while pending.pending:
        link.recv(0.1)
    assert pending.accepted
    link.close()


@pytest.mark.parametrize(
    ("result", "error"),
    [
        (mavlink.MAV_RESULT_DENIED, CommandDeniedError),
        (mavlink.MAV_RESULT_UNSUPPORTED, CommandUnsupportedError),
        (mavlink.MAV_RESULT_FAILED, CommandFailedError),
        (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, CommandFailedError),
    ],
)
def test_refusals_raise_typed_errors_from_command_long(peer, result, error):
    link = connected(peer)

    def answer():
        cmd = recv_type(peer, "COMMAND_LONG")
        peer.mav.command_ack_send(cmd.command, result, 0, 0, 1, 191)

    thread = threading.Thread(target=answer)
    thread.start()
    with pytest.raises(error, match="DO_SET_MODE refused"):
        link.command_long(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0), timeout_s=2.0)
    thread.join()
    link.close()


def test_unanswered_command_is_resent_with_rising_confirmation_then_times_out(peer):
    clock = FakeClock()
    link = connected(peer, clock=clock)
    pending = link.start_command(mavlink.MAV_CMD_DO_SET_MODE, (1, 6), timeout_s=0.5, retries=2)
    confirmations = [recv_type(peer, "COMMAND_LONG").confirmation]
    for _ in range(2):
        clock.t += 0.5
        link.service()
        confirmations.append(recv_type(peer, "COMMAND_LONG").confirmation)
    assert confirmations == [0, 1, 2] and pending.pending
    clock.t += 0.5
    link.service()
    assert isinstance(pending.error, CommandTimeoutError)
    assert "no acknowledgement after 3 sends" in str(pending.error)
    assert link.stats.command_resends == 2
    link.close()


def test_in_progress_extends_the_wait(peer):
    clock = FakeClock()
    link = connected(peer, clock=clock)
    pending = link.start_command(mavlink.MAV_CMD_NAV_LAND, (), timeout_s=0.5, retries=0)
    recv_type(peer, "COMMAND_LONG")
    clock.t += 0.4
    peer.mav.command_ack_send(21, mavlink.MAV_RESULT_IN_PROGRESS, 50, 0, 1, 191)
    while link.recv(0.2) is not None:
        pass
    clock.t += 0.4
    link.service()
    assert pending.pending  # 0.8 s after sending, but only 0.4 s after the progress report
    peer.mav.command_ack_send(21, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
    while pending.pending and link.recv(0.2) is not None:
        pass
    assert pending.accepted
    link.close()


def test_ack_for_another_system_is_not_ours(peer):
    link = connected(peer)
    pending = link.start_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    recv_type(peer, "COMMAND_LONG")
    peer.mav.command_ack_send(400, mavlink.MAV_RESULT_DENIED, 0, 0, 42, 191)
    while link.recv(0.2) is not None:
        pass
    assert pending.pending
    link.close()


def test_param_read_asks_by_name_and_settles_on_its_own_param_value(peer):
    link = connected(peer)
    pending = link.start_param_read("GUID_OPTIONS")
    req = recv_type(peer, "PARAM_REQUEST_READ")
    assert req.param_id == "GUID_OPTIONS" and req.param_index == -1
    assert (req.target_system, req.target_component) == (1, 1)
    peer.mav.param_value_send(b"ATC_ANGLE_BOOST", 1.0, mavlink.MAV_PARAM_TYPE_INT32, 2, 0)
    while link.recv(0.2) is not None:
        pass
    assert pending.pending  # another parameter's value
    peer.mav.param_value_send(b"GUID_OPTIONS", 8.0, mavlink.MAV_PARAM_TYPE_INT32, 2, 1)
    while pending.pending and link.recv(0.2) is not None:
        pass
    assert not pending.pending and pending.value == 8.0 and pending.error is None
    assert link.params == {"ATC_ANGLE_BOOST": 1.0, "GUID_OPTIONS": 8.0}
    link.close()


def test_unanswered_param_read_is_resent_then_times_out(peer):
    clock = FakeClock()
    link = connected(peer, clock=clock)
    pending = link.start_param_read("GUID_OPTIONS", timeout_s=0.5, retries=1)
    recv_type(peer, "PARAM_REQUEST_READ")
    clock.t += 0.5
    link.service()
    assert recv_type(peer, "PARAM_REQUEST_READ").param_id == "GUID_OPTIONS" and pending.pending
    clock.t += 0.5
    link.service()
    assert isinstance(pending.error, ParamTimeoutError) and pending.value is None
    assert "no PARAM_VALUE after 2 sends" in str(pending.error)
    assert pending.waited_s == 1.0
    with pytest.raises(ValueError, match="1 to 16 characters"):
        link.start_param_read("A_NAME_LONGER_THAN_16")
    link.close()


@pytest.mark.parametrize(("kept", "ok"), [(0.12, True), (0.5, False)])
def test_a_parameter_set_is_read_back_and_a_kept_other_value_is_an_error(peer, kept, ok):
    link = connected(peer)
    got = []

    def answer():
        msg = recv_type(peer, "PARAM_SET")
        got.append((msg.param_id, msg.param_value, msg.param_type))
        peer.mav.param_value_send(msg.param_id.encode(), kept, msg.param_type, 1, 0)

    thread = threading.Thread(target=answer)
    thread.start()
    if ok:
        assert link.set_param("MC_ROLLRATE_P", 0.12, timeout_s=2.0) == pytest.approx(0.12)
    else:
        with pytest.raises(ParamMismatchError, match=r"reads back 0\.5"):
            link.set_param("MC_ROLLRATE_P", 0.12, timeout_s=2.0)
    thread.join()
    assert got == [("MC_ROLLRATE_P", pytest.approx(0.12), mavlink.MAV_PARAM_TYPE_REAL32)]
    link.close()

"""sitl.server.commands: what a command does, as PX4 answers it (real simulation, endpoint)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.fc import Result
from sitl.server.commands import (
    INT32_MAX,
    execute,
    param_name,
    param_value,
    requested_param_name,
    set_interval,
    timesync_reply,
)
from sitl.server.endpoint import Endpoint, parse_endpoint
from sitl.server.telemetry import DEFAULT_RATES_HZ, Telemetry
from sitl.simulation import Simulation

VEHICLE = load_vehicle(default_truth_path())
NO_PARAMS = (0.0,) * 7


@pytest.fixture
def rig():
    sim = Simulation(VEHICLE, seed=2)
    ep = Endpoint(parse_endpoint("udpin:127.0.0.1:0"), DEFAULT_RATES_HZ)
    yield sim, Telemetry(sim), ep
    ep.sock.close()


def _run(rig, command: int, *params: float):
    sim, telemetry, ep = rig
    followups: list = []
    p = tuple(params) + NO_PARAMS[len(params) :]
    return execute(sim, telemetry, ep, command, p, followups), followups


def test_arming_takes_only_zero_or_one_and_then_arms(rig):
    reply, _ = _run(rig, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 2.0)
    assert reply.result == Result.DENIED and "param1 must be 0 or 1" in reply.reason
    reply, _ = _run(rig, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert reply.accepted and rig[0].fc.armed


def test_set_mode_needs_px4_custom_modes(rig):
    reply, _ = _run(rig, mavlink.MAV_CMD_DO_SET_MODE, 0.0, fcm.HOLD.custom_mode)
    assert reply.result == Result.DENIED and "custom modes" in reply.reason
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    reply, _ = _run(
        rig, mavlink.MAV_CMD_DO_SET_MODE, flag, fcm.MainMode.AUTO, fcm.AutoSubMode.LOITER
    )
    assert reply.accepted and rig[0].fc.mode == fcm.HOLD


def test_message_intervals_default_off_clamped_and_bounded(rig):
    sim, _, ep = rig
    attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert set_interval(sim, ep, attitude, 1.0).accepted
    assert ep.streams[attitude].interval_us == round(1e6 / sim.physics_rate_hz)  # one tick
    assert set_interval(sim, ep, attitude, -1.0).accepted
    assert ep.streams[attitude].interval_us == 0
    assert set_interval(sim, ep, attitude, 0.0).accepted
    assert ep.streams[attitude].interval_us == round(1e6 / DEFAULT_RATES_HZ[attitude])
    assert set_interval(sim, ep, attitude, INT32_MAX + 1.0).result == Result.DENIED
    assert set_interval(sim, ep, 9999, 1000.0).result == Result.DENIED


def test_get_message_interval_answers_with_message_interval(rig):
    attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
    reply, followups = _run(rig, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, attitude)
    assert reply.accepted
    assert [(m.message_id, m.interval_us) for m in followups] == [
        (attitude, round(1e6 / DEFAULT_RATES_HZ[attitude]))
    ]
    reply, followups = _run(rig, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 9999.0)
    assert reply.result == Result.DENIED and followups == []


def test_requested_messages_follow_the_ack_and_unknown_ones_are_denied(rig):
    reply, followups = _run(rig, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
    assert reply.accepted and [m.get_type() for m in followups] == ["AUTOPILOT_VERSION"]
    reply, _ = _run(rig, mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_TIMESYNC))
    assert reply.result == Result.DENIED and "cannot be requested" in reply.reason
    # no attitude target before the attitude loop ran: nothing to send yet
    target = float(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET)
    reply, _ = _run(rig, mavlink.MAV_CMD_REQUEST_MESSAGE, target)
    assert reply.result == Result.TEMPORARILY_REJECTED


def test_an_unknown_command_is_unsupported(rig):
    reply, followups = _run(rig, 31999)
    assert reply.result == Result.UNSUPPORTED and followups == []


def test_parameters_are_named_and_valued_as_the_flight_controller_holds_them(rig):
    sim, _, ep = rig
    assert param_name(b"COM_OF_LOSS_T\x00\x00\x00") == "COM_OF_LOSS_T"
    assert param_name("MPC_THR_HOVER") == "MPC_THR_HOVER"
    msg = param_value(sim, ep, "COM_OF_LOSS_T")
    names = sorted(fcm.PARAM_SPECS)
    assert (msg.param_count, msg.param_index) == (len(names), names.index("COM_OF_LOSS_T"))
    assert msg.param_value == pytest.approx(sim.fc.params["COM_OF_LOSS_T"])


def test_a_parameter_is_requested_by_index_or_by_name_and_unknown_ones_are_none():
    names = sorted(fcm.PARAM_SPECS)
    assert requested_param_name(0, b"") == names[0]
    assert requested_param_name(len(names), b"") is None
    assert requested_param_name(-1, b"MPC_LAND_SPEED\x00\x00") == "MPC_LAND_SPEED"
    assert requested_param_name(-1, b"NO_SUCH") is None


def test_timesync_requests_get_our_clock_in_ns_and_their_stamp_back(rig):
    sim, _, ep = rig
    sim.advance(1234)
    client = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    request = mavlink.MAVLink(None).decode(
        bytearray(client.timesync_encode(0, 987_654_321).pack(client))
    )
    reply = timesync_reply(sim, ep, request)
    assert (reply.tc1, reply.ts1) == (sim.t_us * 1000, 987_654_321)
    answer = mavlink.MAVLink(None).decode(
        bytearray(client.timesync_encode(5, 987_654_321).pack(client))
    )
    assert timesync_reply(sim, ep, answer) is None

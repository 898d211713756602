"""companion.runtime.ground: the ground phases' commands over a real link to a scripted
pymavlink vehicle on loopback UDP, each answer turned into the next step as a value."""

import io

from link_peer import connected, recv_type

from companion.link import ARDUPILOT_PROFILE, mavlink
from companion.runtime.config import OUTPUT_ATTITUDE, OUTPUT_MOTORS, FlightConfig
from companion.runtime.ground import (
    DISARM_ATTEMPTS,
    DISARM_RETRY_S,
    GroundPhases,
)
from companion.runtime.handshake import Commander
from companion.runtime.phase import Abort, Disarmed, Go, Phase, Stop
from companion.runtime.report import FlightReport


def _ground(link, **config) -> tuple[GroundPhases, io.StringIO]:
    said = io.StringIO()
    cfg = FlightConfig(**config)
    ground = GroundPhases(Commander(link, cfg), cfg, FlightReport(), lambda t: said.write(t))
    return ground, said


def _answer(peer, link, ground, command, result=mavlink.MAV_RESULT_ACCEPTED):
    """The vehicle acknowledges the COMMAND_LONG it got; the link takes the answer."""
    msg = recv_type(peer, "COMMAND_LONG")
    assert msg.command == command
    peer.mav.command_ack_send(command, result)
    for _ in range(100):
        link.recv(0.02)
        if not ground.pending.pending:
            return msg
    raise AssertionError("the acknowledgement did not arrive")


def test_px4_configures_straight_away_and_ardupilot_reads_its_parameters_first(peer):
    link = connected(peer)
    ground, _ = _ground(link, output=OUTPUT_ATTITUDE)
    assert ground.choose_profile(mavlink.MAV_AUTOPILOT_PX4) is None
    assert ground.start() == Go(Phase.CONFIGURE)
    assert ground.choose_profile(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) is None
    assert ground.profile is ARDUPILOT_PROFILE
    assert ground.start() == Go(Phase.PREFLIGHT)
    link.close()


def test_the_motor_output_is_refused_on_ardupilot_before_any_command(peer):
    link = connected(peer)
    ground, _ = _ground(link, output=OUTPUT_MOTORS)
    step = ground.choose_profile(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert type(step) is Stop and step.kind == "unsupported output"
    assert ground.pending is None
    link.close()


def test_offboard_asks_for_the_mode_then_goes_to_arming_once_accepted(peer):
    link = connected(peer)
    ground, said = _ground(link)
    assert ground.advance(Phase.OFFBOARD, 1.0) is None  # DO_SET_MODE sent
    assert ground.advance(Phase.OFFBOARD, 1.0) is None  # not answered yet
    msg = _answer(peer, link, ground, mavlink.MAV_CMD_DO_SET_MODE)
    assert (msg.param1, msg.param2) == ground.profile.control_mode_params[:2]
    assert ground.advance(Phase.OFFBOARD, 1.0) == Go(Phase.ARMING)
    assert "vehicle accepted OFFBOARD" in said.getvalue()
    ground.enter_arming()
    _answer(peer, link, ground, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not ground.arm_accepted
    assert ground.advance(Phase.ARMING, 1.0) is None and ground.arm_accepted
    link.close()


def test_a_refused_mode_aborts(peer):
    link = connected(peer)
    ground, _ = _ground(link)
    ground.advance(Phase.OFFBOARD, 1.0)
    _answer(peer, link, ground, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED)
    step = ground.advance(Phase.OFFBOARD, 1.0)
    assert type(step) is Abort and step.kind == "command refused"
    link.close()


def test_a_refused_disarm_is_retried_later_then_the_acknowledged_one_ends_the_flight(peer):
    link = connected(peer)
    ground, said = _ground(link)
    ground.enter_disarming(disarm_at_s=5.0, touchdown_s=4.7)
    vehicle = link.vehicle
    vehicle.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
    ground.disarm_when_landed(5.0, vehicle)  # the vehicle says it is still flying
    assert ground.pending is None
    vehicle.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
    ground.disarm_when_landed(4.9, vehicle)  # not due yet
    assert ground.pending is None
    ground.disarm_when_landed(5.0, vehicle)
    assert ground.pending is not None and ground.disarm_attempts == 1
    _answer(
        peer,
        link,
        ground,
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    )
    assert ground.advance(Phase.DISARMING, 5.1) is None  # retried, not aborted
    assert ground.disarm_at_s == 5.1 + DISARM_RETRY_S and "retrying" in said.getvalue()
    ground.disarm_when_landed(ground.disarm_at_s, vehicle)
    _answer(peer, link, ground, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ground.advance(Phase.DISARMING, 5.7) == Disarmed()
    link.close()


def test_disarms_refused_every_time_abort_after_the_last_attempt(peer):
    link = connected(peer)
    ground, _ = _ground(link)
    ground.enter_disarming(0.0, 0.0)
    step = None
    for attempt in range(DISARM_ATTEMPTS + 1):
        ground.disarm_when_landed(ground.disarm_at_s, None)
        _answer(peer, link, ground, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED)
        step = ground.advance(Phase.DISARMING, float(attempt))
        if step is not None:
            break
    assert type(step) is Abort and ground.disarm_attempts == DISARM_ATTEMPTS
    link.close()

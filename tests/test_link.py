"""The MAVLink link against a scripted pymavlink peer on loopback UDP."""

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from link_peer import FakeClock, connected, link_to, recv_type, vehicle_heartbeat
from pymavlink import mavutil

from companion import frames, wire
from companion.esc_status import pack_esc_status
from companion.link import (
    ARDUPILOT_PROFILE,
    COMPANION_COMPONENT_ID,
    PX4_PROFILE,
    ConnectError,
    Link,
    LinkError,
    TelemetryAssembler,
    UnknownAutopilotError,
    VehicleInfo,
    VehicleNotFoundError,
    angle_boost_verdict,
    copter_guided,
    esc_status_from_frame,
    guid_options_verdict,
    motor_output_refusal,
    preflight_verdict,
    px4_offboard,
    resolve_autopilot,
    state_from_mavlink,
)
from companion.link.vehicle_info import ECHO_BACKLOG

mavlink = mavutil.mavlink


def test_state_from_mavlink_converts_ned_frd_to_nwu_flu():
    s = state_from_mavlink(1234, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (1, 2, 3), (4, 5, 6))
    assert s.t_s == 1.234
    np.testing.assert_allclose(s.pos_nwu_m, [1, -2, -3])
    np.testing.assert_allclose(s.vel_nwu_m_s, [4, -5, -6])
    np.testing.assert_allclose(s.euler_rad, frames.euler_ned_frd_to_nwu_flu([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(s.rate_flu_rad_s, [0.4, -0.5, -0.6])


def test_assembler_pairs_attitude_and_position_of_the_same_step_once():
    asm = TelemetryAssembler()
    assert asm.attitude(4, (0, 0, 0), (0, 0, 0)) is None
    state = asm.local_position(4, (1, 2, 3), (0, 0, 0))
    assert state is not None and state.t_s == 0.004
    # The same stamps again are not fresh.
    assert asm.attitude(4, (0, 0, 0), (0, 0, 0)) is None
    assert asm.local_position(8, (1, 2, 3), (0, 0, 0)) is None
    assert asm.attitude(8, (0, 0, 0), (0, 0, 0)).t_s == 0.008
    assert asm.states == 2


def test_assembler_rejects_non_finite_fields_and_far_apart_stamps():
    asm = TelemetryAssembler()
    assert asm.attitude(4, (math.nan, 0, 0), (0, 0, 0)) is None
    assert asm.rejected == 1
    assert asm.attitude(4, (0, 0, 0), (0, 0, 0)) is None
    assert asm.local_position(400, (0, 0, 0), (0, 0, 0)) is None  # 0.4 s apart
    assert asm.attitude(400, (0, 0, 0), (0, 0, 0)).t_s == 0.4


def test_heartbeat_says_onboard_controller_from_component_191_once_a_second(peer):
    clock = FakeClock()
    link = link_to(peer, clock=clock)
    link.service()
    hb = recv_type(peer, "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.get_srcComponent() == COMPANION_COMPONENT_ID == 191
    clock.t += 0.5
    link.service()
    assert peer.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is None
    clock.t += 0.5
    link.service()
    recv_type(peer, "HEARTBEAT")
    link.close()


def test_wait_vehicle_ignores_ground_stations_and_other_companions(peer):
    link = link_to(peer)
    link.send_heartbeat()
    recv_type(peer, "HEARTBEAT")
    peer.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    peer.mav.heartbeat_send(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4
    )
    vehicle_heartbeat(peer, custom_mode=6 << 16, base_mode=1 | 128)
    vehicle = link.wait_vehicle(2.0)
    assert (vehicle.system_id, vehicle.component_id) == (1, 1)
    assert vehicle.offboard and vehicle.armed
    assert link.stats.foreign == 2
    link.close()


def test_no_vehicle_is_a_typed_error_after_the_timeout(peer):
    link = link_to(peer)
    with pytest.raises(VehicleNotFoundError, match="no vehicle heartbeat"):
        link.wait_vehicle(0.2)
    link.close()


def test_attitude_setpoint_is_sent_as_frd_in_ned(peer):
    link = connected(peer)
    euler_nwu_flu = np.array([0.1, 0.2, 0.3])
    link.send_attitude_target(
        1.5, frames.quat_from_euler(euler_nwu_flu), np.array([0.4, 0.5, 0.6]), 0.45
    )
    msg = recv_type(peer, "SET_ATTITUDE_TARGET")
    assert msg.time_boot_ms == 1500 and (msg.target_system, msg.target_component) == (1, 1)
    euler_ned_frd = frames.euler_from_quat(np.array(msg.q))
    np.testing.assert_allclose(euler_ned_frd, [0.1, -0.2, -0.3], atol=1e-6)
    np.testing.assert_allclose(
        (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), [0.4, -0.5, -0.6], atol=1e-6
    )
    assert msg.thrust == pytest.approx(0.45) and msg.type_mask == 0
    link.close()


def test_motor_setpoint_carries_px4_order_armed_mode_and_lockstep_flag(peer):
    link = connected(peer)
    link.send_actuator_controls(2.0, np.array([0.1, 0.2, 1.3, -0.1]), armed=True, lockstep=True)
    msg = recv_type(peer, "HIL_ACTUATOR_CONTROLS")
    assert msg.time_usec == 2_000_000
    np.testing.assert_allclose(msg.controls[:4], [0.1, 0.2, 1.0, 0.0], atol=1e-6)
    assert all(c == 0 for c in msg.controls[4:])
    assert msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert msg.flags == mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    link.send_actuator_controls(2.004, np.zeros(4), armed=False, lockstep=False)
    msg = recv_type(peer, "HIL_ACTUATOR_CONTROLS")
    assert msg.mode == 0 and msg.flags == 0
    link.close()


def test_setpoints_need_a_vehicle_first(peer):
    link = link_to(peer)
    with pytest.raises(LinkError, match="no vehicle"):
        link.send_attitude_target(0.0, np.array([1.0, 0, 0, 0]), np.zeros(3), 0.0)
    link.close()


def test_an_unopenable_url_is_a_connect_error():
    with pytest.raises(ConnectError, match="cannot open"):
        Link("udpin:256.1.1.1:14540")


CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_the_heartbeat_autopilot_chooses_the_profile_unless_one_is_asked_for():
    ardupilot, px4 = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4
    assert resolve_autopilot(ardupilot) is ARDUPILOT_PROFILE
    assert resolve_autopilot(px4) is PX4_PROFILE
    # Any other stack keeps the PX4 behaviour the companion always had.
    assert resolve_autopilot(mavlink.MAV_AUTOPILOT_GENERIC) is PX4_PROFILE
    assert resolve_autopilot(ardupilot, "px4") is PX4_PROFILE
    assert resolve_autopilot(px4, "ardupilot") is ARDUPILOT_PROFILE
    with pytest.raises(UnknownAutopilotError, match="auto, px4, ardupilot"):
        resolve_autopilot(px4, "betaflight")


def test_guided_is_arducopter_custom_mode_4_with_the_custom_mode_flag():
    assert copter_guided(CUSTOM, 4)
    assert copter_guided(CUSTOM | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4)
    assert not copter_guided(0, 4)  # no custom-mode flag: not a mode number
    assert not copter_guided(CUSTOM, 9)  # LAND
    assert not copter_guided(CUSTOM, 6 << 16)  # PX4's OFFBOARD
    vehicle = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    vehicle.base_mode, vehicle.custom_mode = CUSTOM, 4
    assert vehicle.guided and not vehicle.offboard
    assert ARDUPILOT_PROFILE.in_charge(CUSTOM, 4) and not ARDUPILOT_PROFILE.in_charge(CUSTOM, 5)


def test_px4_offboard_is_main_mode_6_not_arducopter_mode_6():
    assert px4_offboard(CUSTOM, 6 << 16)
    assert not px4_offboard(CUSTOM, 6)  # ArduCopter's RTL
    assert PX4_PROFILE.in_charge(CUSTOM, 6 << 16) and not PX4_PROFILE.in_charge(CUSTOM, 4)


def test_each_profile_asks_for_its_own_mode_and_landing():
    assert PX4_PROFILE.control_mode_params[:2] == (CUSTOM, 6)
    assert PX4_PROFILE.land_command == mavlink.MAV_CMD_NAV_LAND
    assert ARDUPILOT_PROFILE.control_mode_params[:2] == (CUSTOM, 4)
    assert ARDUPILOT_PROFILE.land_command == mavlink.MAV_CMD_DO_SET_MODE
    assert ARDUPILOT_PROFILE.land_params[:2] == (CUSTOM, 9)
    # ArduPilot turns COMMAND_LONG into COMMAND_INT (integer x, y): no NaN for it.
    assert not any(math.isnan(p) for p in ARDUPILOT_PROFILE.control_mode_params)
    assert not any(math.isnan(p) for p in ARDUPILOT_PROFILE.land_params)


def test_motor_output_is_refused_on_ardupilot_only_and_points_to_the_attitude_output():
    assert motor_output_refusal(PX4_PROFILE) is None
    refusal = motor_output_refusal(ARDUPILOT_PROFILE)
    assert refusal is not None and "--output attitude" in refusal


@pytest.mark.parametrize(("value", "to_set"), [(0.0, 8), (1.0, 9), (7.0, 15), (64.0, 72)])
def test_guid_options_with_bit3_clear_refuses_and_names_the_value_to_set(value, to_set):
    verdict = guid_options_verdict(value, 1.0)
    assert not verdict.ok
    assert f"GUID_OPTIONS is {int(value)}" in verdict.message
    assert f"set GUID_OPTIONS = {to_set}" in verdict.message


@pytest.mark.parametrize("value", [8.0, 9.0, 255.0])
def test_guid_options_with_bit3_set_passes(value):
    assert guid_options_verdict(value, 1.0).ok
    assert guid_options_verdict(value, 1.0).message == ""


@pytest.mark.parametrize("value", [None, math.nan])
def test_unread_guid_options_refuses(value):
    verdict = guid_options_verdict(value, 4.0)
    assert (
        not verdict.ok and "no answer to PARAM_REQUEST_READ GUID_OPTIONS in 4 s" in verdict.message
    )


def test_angle_boost_is_a_warning_and_only_when_on_or_unread():
    assert angle_boost_verdict(0.0, 1.0).message == ""
    on = angle_boost_verdict(1.0, 1.0)
    assert on.ok and "set ATC_ANGLE_BOOST = 0" in on.message
    unread = angle_boost_verdict(None, 1.0)
    assert unread.ok and "no answer" in unread.message
    assert preflight_verdict("ATC_ANGLE_BOOST", 1.0, 1.0) == on
    with pytest.raises(KeyError):
        preflight_verdict("NO_SUCH_PARAM", 0.0, 1.0)


# ----- trust: the vehicle's address, system and component; signing ------------------------


def test_a_listening_link_answers_only_the_vehicle_once_bound():
    link = Link("udpin:127.0.0.1:0")
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.local_port}", source_system=1)
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.local_port}", source_system=9)
    try:
        stranger.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        link.recv(0.5)
        vehicle_heartbeat(vehicle)
        link.wait_vehicle(2.0)
        # Before the vehicle was found the stranger was heard and answered too.
        while stranger.recv_match(blocking=True, timeout=0.1) is not None:
            pass
        link.send_heartbeat()
        assert recv_type(vehicle, "HEARTBEAT").type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert stranger.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3) is None
    finally:
        vehicle.close()
        stranger.close()
        link.close()


def test_the_echoes_waiting_to_be_judged_are_bounded_to_the_newest():
    vehicle = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    for k in range(ECHO_BACKLOG + 5):
        vehicle.add_echo(vehicle.motor_echoes, (float(k), (1500.0,) * 4))
    assert [t for t, _ in vehicle.motor_echoes] == [float(k) for k in range(5, ECHO_BACKLOG + 5)]


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 2**40),
    st.lists(st.integers(-(2**31), 2**31 - 1), min_size=4, max_size=4),
    st.integers(0, 255),
)
def test_esc_status_frames_round_trip(time_usec, rpm, seq):
    encoder = wire.FrameEncoder(wire.ESC_STATUS, 7, 1)
    frame = encoder.frame_payload(seq, pack_esc_status(0, time_usec, rpm, [0.0] * 4, [0.0] * 4))
    system, report = esc_status_from_frame(frame)
    assert system == 7 and report.t_s == time_usec / 1e6
    assert report.values == tuple(float(v) for v in rpm)
    other = encoder.frame_payload(seq, pack_esc_status(4, time_usec, rpm, [0.0] * 4, [0.0] * 4))
    assert esc_status_from_frame(other) is None  # ESCs 5-8

"""companion.link.receive: the receive path (the inline v2 telemetry decode, pymavlink for the
rest, the checks of sender and address, counting and logging) against a scripted pymavlink peer
on loopback UDP."""

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from link_peer import connected, link_to, recv_type, vehicle_heartbeat
from pymavlink import mavutil

from companion import wire
from companion.esc_status import pack_esc_status
from companion.link import (
    MAX_DATAGRAMS_PER_PUMP,
    VehicleInfo,
)
from companion.signing import LinkSigning

mavlink = mavutil.mavlink


def test_telemetry_becomes_states_in_the_papers_frames(peer):
    link = connected(peer)
    peer.mav.attitude_send(2000, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    peer.mav.local_position_ned_send(2000, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
    states = []
    for _ in range(20):
        link.recv(0.1)
        states += link.take_states()
        if states:
            break
    (state,) = states
    assert state.t_s == 2.0
    np.testing.assert_allclose(state.pos_nwu_m, [1.0, -2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(state.euler_rad, [0.1, -0.2, -0.3], atol=1e-6)
    link.close()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=5))
def test_garbage_datagrams_never_raise_and_valid_traffic_still_flows(blobs):
    # A fresh peer per example: a udpin endpoint stops writing to anyone after a dead client.
    peer = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    link = connected(peer)
    for blob in blobs:
        peer.write(blob)
    # A v2 frame with a valid layout but an unknown message id and a bad checksum.
    peer.write(bytes([0xFD, 4, 0, 0, 9, 1, 1, 0xFF, 0xFF, 0xFF, 1, 2, 3, 4, 0, 0]))
    peer.mav.attitude_send(5000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    peer.mav.local_position_ned_send(5000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    states = []
    for _ in range(50):
        link.recv(0.05)
        states += link.take_states()
        if states:
            break
    assert [s.t_s for s in states] == [5.0]
    link.close()
    peer.close()


def _datagram(mav, t_ms, zeros=False):
    z = 0.0 if zeros else 0.25
    return (
        mav.attitude_encode(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, z).pack(mav)
        + mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)
        + mav.local_position_ned_encode(t_ms, 1.0, 2.0, -3.0, 0.1, 0.0, z).pack(mav)
    )


def _bare_link(peer, **kwargs):
    link = link_to(peer, **kwargs)
    link.vehicle = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    return link


def test_a_batched_datagram_gives_its_state_and_every_message(peer):
    link = _bare_link(peer)
    mav = mavlink.MAVLink(None, 1, 1)
    # Trailing zeros trimmed from the payloads must decode as zeros.
    assert link._process_datagram(_datagram(mav, 4000, zeros=True), None) == 3
    (state,) = link.take_states()
    assert state.t_s == 4.0
    np.testing.assert_allclose(state.pos_nwu_m, [1.0, -2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(state.vel_nwu_m_s, [0.1, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(state.rate_flu_rad_s, [0.0, 0.0, 0.0], atol=1e-6)
    assert link.vehicle.heartbeats == 1 and link.stats.received == 3
    link.close()


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.lists(st.one_of(st.just(0.0), st.floats(-10.0, 10.0, width=32)), min_size=12, max_size=12),
)
def test_the_fast_telemetry_path_gives_the_states_pymavlinks_parser_gives(t_ms, v):
    # the inline decoder (companion.wire's CRC, precompiled structs) against pymavlink's
    peer = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    mav = mavlink.MAVLink(None, 1, 1)
    data = mav.attitude_encode(t_ms, *v[:6]).pack(mav) + mav.local_position_ned_encode(
        t_ms, *v[6:]
    ).pack(mav)
    fast, general = _bare_link(peer), _bare_link(peer)
    general._fast_rx = {}
    try:
        assert fast._process_datagram(data, None) == general._process_datagram(data, None) == 2
        (a,), (b,) = fast.take_states(), general.take_states()
        assert a.t_s == b.t_s
        for name in ("pos_nwu_m", "vel_nwu_m_s", "euler_rad", "rate_flu_rad_s"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    finally:
        fast.close()
        general.close()
        peer.close()


def test_a_corrupted_telemetry_frame_is_counted_and_the_rest_still_decodes(peer):
    link = _bare_link(peer)
    mav = mavlink.MAVLink(None, 1, 1)
    data = bytearray(_datagram(mav, 8000))
    data[14] ^= 0x40  # a bit of ATTITUDE's payload
    link._process_datagram(bytes(data), None)
    assert link.stats.bad_packets >= 1 and link.take_states() == []
    assert link.vehicle.heartbeats == 1  # the frames after it were found again
    link.close()


def test_a_cut_frame_at_the_end_of_a_datagram_is_bad_not_fatal(peer):
    link = _bare_link(peer)
    mav = mavlink.MAVLink(None, 1, 1)
    data = _datagram(mav, 12000)
    link._process_datagram(data[:-5], None)
    assert link.stats.bad_packets == 1 and link.take_states() == []
    link._process_datagram(_datagram(mav, 16000), None)
    assert [s.t_s for s in link.take_states()] == [16.0]
    link.close()


def test_telemetry_of_another_system_is_foreign(peer):
    link = _bare_link(peer)
    other = mavlink.MAVLink(None, 7, 1)
    link._process_datagram(_datagram(other, 4000), None)
    assert link.take_states() == [] and link.stats.foreign == 3
    link.close()


def test_pump_logs_each_packet_of_a_datagram_with_one_stamp(peer, tmp_path):
    from companion.flightlog import FlightLog, read_tlog

    log = FlightLog(tmp_path / "f")
    link = connected(peer, log=log)
    mav = peer.mav
    peer.write(_datagram(mav, 4000))
    for _ in range(50):
        if link.pump(0.05):
            break
    link.send_actuator_controls(4.0, [0.5, 0.5, 0.5, 0.5], armed=True, lockstep=True)
    link.close()
    log.close()
    records = list(read_tlog(log.tlog_path))
    types = [mavlink.MAVLink(None).decode(bytearray(p)).get_type() for _, p in records]
    assert types[-4:] == ["ATTITUDE", "HEARTBEAT", "LOCAL_POSITION_NED", "HIL_ACTUATOR_CONTROLS"]
    assert len({u for u, _ in records[-4:-1]}) == 1
    log_reader = mavutil.mavlink_connection(str(log.tlog_path))
    seen = []
    while (msg := log_reader.recv_match()) is not None:
        seen.append(msg.get_type())
    assert seen.count("LOCAL_POSITION_NED") == 1 and "HIL_ACTUATOR_CONTROLS" in seen


# ----- flight stacks: PX4 and ArduCopter --------------------------------------------------


def _states_after(link, peer_send, tries=20):
    peer_send()
    states = []
    for _ in range(tries):
        link.recv(0.05)
        states += link.take_states()
        if states:
            break
    return states


def _telemetry(mav, t_ms):
    mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    mav.local_position_ned_send(t_ms, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)


def test_once_bound_the_link_hears_only_the_vehicles_address(peer):
    link = connected(peer)
    intruder = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{link.local_port}", source_system=1, source_component=1
    )
    try:
        # The vehicle's own ids from another socket: a disarming heartbeat and a state.
        intruder.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
        assert _states_after(link, lambda: _telemetry(intruder.mav, 5000), tries=5) == []
        assert link.stats.foreign_address >= 3
        assert link.vehicle.heartbeats == 1
        assert len(_states_after(link, lambda: _telemetry(peer.mav, 6000))) == 1
    finally:
        intruder.close()
        link.close()


def test_one_pump_sheds_a_flood_from_another_address_and_reads_the_vehicle_behind_it(peer):
    link = connected(peer)
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    datagrams = 3 * MAX_DATAGRAMS_PER_PUMP  # few and small: the socket's buffer holds them
    try:
        for _ in range(datagrams):
            flood.sendto(b"\xfd" * 8, ("127.0.0.1", link.local_port))
        _telemetry(peer.mav, 7000)  # queued behind the flood (loopback delivers at once)
        link.pump(1.0)
        assert link.stats.foreign_address == datagrams
        assert len(link.take_states()) == 1
    finally:
        flood.close()
        link.close()


def test_telemetry_from_another_component_of_the_vehicles_system_is_foreign(peer):
    link = connected(peer)
    other = mavutil.mavlink.MAVLink(peer, srcSystem=1, srcComponent=42)
    assert _states_after(link, lambda: _telemetry(other, 5000), tries=5) == []
    assert link.stats.foreign >= 2
    link.close()


def _signed(conn, secret):
    LinkSigning(secret).attach(conn.mav, link_id=0, unix_time_s=time.time())
    return conn


def test_a_signed_link_takes_only_frames_signed_with_its_key(peer):
    secret, wrong = bytes(range(32)), bytes(32)
    signing = LinkSigning(secret)
    link = link_to(peer, signing=signing)
    _signed(peer, secret)
    link.send_heartbeat()
    hb = recv_type(peer, "HEARTBEAT")
    assert hb.get_header().incompat_flags & 1  # the companion signs what it sends
    vehicle_heartbeat(peer)
    link.wait_vehicle(2.0)
    assert len(_states_after(link, lambda: _telemetry(peer.mav, 2000))) == 1
    unsigned = mavutil.mavlink.MAVLink(peer, srcSystem=1, srcComponent=1)
    assert _states_after(link, lambda: _telemetry(unsigned, 3000), tries=5) == []
    forger = mavutil.mavlink.MAVLink(peer, srcSystem=1, srcComponent=1)
    LinkSigning(wrong).attach(forger, link_id=0, unix_time_s=time.time())
    assert _states_after(link, lambda: _telemetry(forger, 4000), tries=5) == []
    assert signing.counters.unsigned >= 2 and signing.counters.bad_signature >= 2
    assert len(_states_after(link, lambda: _telemetry(peer.mav, 5000))) == 1
    link.close()


def test_motor_output_reports_arrive_stamped_on_the_vehicle_clock(peer):
    link = connected(peer)
    peer.mav.actuator_output_status_send(
        1_234_000, 4, [1500.0, 1510.0, 1520.0, 1530.0] + [0.0] * 28
    )
    peer.mav.servo_output_raw_send(1_238_000, 0, 1400, 1410, 1420, 1430, 0, 0, 0, 0)
    peer.mav.servo_output_raw_send(1_238_000, 1, 1, 2, 3, 4, 0, 0, 0, 0)  # AUX port: not motors
    encoder = wire.FrameEncoder(wire.ESC_STATUS, peer.mav.srcSystem, peer.mav.srcComponent)
    frame = encoder.frame_payload(peer.mav.seq, pack_esc_status(
        0, 1_242_000, [6000, -6100, 6200, 6300], [12.1] * 4, [1.0] * 4))  # fmt: skip
    peer.write(frame)
    peer.write(frame[:-1] + bytes([frame[-1] ^ 0xFF]))  # a bad checksum: dropped
    reports = []
    for _ in range(40):
        link.recv(0.05)
        reports += link.take_motor_reports()
        if len(reports) >= 3:
            break
    link.recv(0.1)
    reports += link.take_motor_reports()
    assert [(r.message, r.kind, r.t_s) for r in reports] == [
        ("ACTUATOR_OUTPUT_STATUS", "pwm", 1.234),
        ("SERVO_OUTPUT_RAW", "pwm", 1.238),
        ("ESC_STATUS", "rpm", 1.242),
    ]
    assert reports[0].values == (1500.0, 1510.0, 1520.0, 1530.0)
    assert reports[2].values == (6000.0, -6100.0, 6200.0, 6300.0)
    # the PWM reports wait, each with its time, for the obedience watch to judge them all
    assert link.vehicle.motor_echoes == [
        (1.234, (1500.0, 1510.0, 1520.0, 1530.0)),
        (1.238, (1400.0, 1410.0, 1420.0, 1430.0)),
    ]
    link.close()


def test_the_attitude_target_echo_is_read_on_the_fast_path_as_pymavlink_reads_it(peer):
    link = connected(peer)
    q = [0.9, 0.1, -0.2, 0.3]
    peer.mav.attitude_target_send(1234, 0, q, 0.1, 0.2, 0.3, 0.55)
    for _ in range(40):
        link.recv(0.05)
        if link.vehicle.attitude_targets:
            break
    target, thrust = link.vehicle.attitude_target
    np.testing.assert_allclose(target, q, rtol=1e-6)
    assert thrust == pytest.approx(0.55, rel=1e-6)
    assert link.vehicle.attitude_targets == 1
    [(t_s, echo_q, echo_thrust)] = link.vehicle.attitude_echoes
    assert t_s == 1.234 and echo_thrust == pytest.approx(0.55, rel=1e-6)
    np.testing.assert_allclose(echo_q, q, rtol=1e-6)
    link.close()


def _esc_status_frame(mav, time_usec):
    encoder = wire.FrameEncoder(wire.ESC_STATUS, mav.srcSystem, mav.srcComponent)
    payload = pack_esc_status(0, time_usec, [6000, 6100, 6200, 6300], [12.0] * 4, [1.0] * 4)
    return encoder.frame_payload(mav.seq, payload)


def test_an_esc_status_among_the_telemetry_of_one_datagram_is_received_not_bad(peer):
    link = connected(peer)
    received = link.stats.received
    mav = peer.mav
    peer.write(
        mav.attitude_encode(3000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)
        + _esc_status_frame(mav, 3_000_000)
        + mav.local_position_ned_encode(3000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav)
    )
    reports, states = [], []
    for _ in range(40):
        link.pump(0.05)
        reports += link.take_motor_reports()
        states += link.take_states()
        if states:
            break
    assert [(r.message, r.t_s, r.values) for r in reports] == [
        ("ESC_STATUS", 3.0, (6000.0, 6100.0, 6200.0, 6300.0))
    ]
    assert [s.t_s for s in states] == [3.0]
    assert link.stats.bad_packets == 0
    assert link.stats.received == received + 3
    link.close()


def test_a_corrupted_esc_status_is_bad_once_and_the_frame_after_it_still_decodes(peer):
    link = connected(peer)
    mav = peer.mav
    frame = bytearray(_esc_status_frame(mav, 4_000_000))
    frame[12] ^= 0x01  # one bit of the payload: the checksum no longer holds
    attitude = mav.attitude_encode(4000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)
    peer.write(bytes(frame) + attitude)
    position = (4000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    states = _states_after(link, lambda: mav.local_position_ned_send(*position))
    assert [s.t_s for s in states] == [4.0]
    assert link.take_motor_reports() == []
    assert link.stats.bad_packets >= 1
    link.close()


def test_a_signed_link_refuses_an_esc_status_it_cannot_check_the_signature_of(peer):
    # pymavlink passes an unknown message on without its signature check
    secret = bytes(range(32))
    link = link_to(peer, signing=LinkSigning(secret))
    _signed(peer, secret)
    link.send_heartbeat()
    recv_type(peer, "HEARTBEAT")
    vehicle_heartbeat(peer)
    link.wait_vehicle(2.0)
    peer.write(_esc_status_frame(peer.mav, 5_000_000))
    assert len(_states_after(link, lambda: _telemetry(peer.mav, 5000))) == 1
    assert link.take_motor_reports() == []
    assert link.stats.bad_packets >= 1
    link.close()

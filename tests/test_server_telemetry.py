"""sitl.server.telemetry: the messages about the simulation, and their fast wire path pinned
to pymavlink's (the same bytes)."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion import frames
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.sensors import Measurement
from sitl.server.endpoint import Endpoint, parse_endpoint
from sitl.server.telemetry import (
    DEFAULT_RATES_HZ,
    STATUSTEXT_LEN,
    Snapshot,
    Telemetry,
    statustext_chunks,
)
from sitl.simulation import Simulation
from sitl.wind import WindConfig

VEHICLE = load_vehicle(default_truth_path())
GUSTY = WindConfig.preset("severe", 6.0, 1.0)


@pytest.fixture(scope="module")
def endpoint():
    ep = Endpoint(parse_endpoint("udpin:127.0.0.1:0"), DEFAULT_RATES_HZ)
    yield ep
    ep.sock.close()


def _flying(seed: int, ticks: int) -> Simulation:
    sim = Simulation(VEHICLE, wind_config=GUSTY, seed=seed, start_airborne=True)
    sim.advance(ticks)
    return sim


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**16), st.integers(1, 3000), st.integers(0, 255))
def test_the_fast_attitude_and_position_frames_are_pymavlinks_bytes(endpoint, seed, ticks, seq):
    telemetry = Telemetry(_flying(seed, ticks))
    for build in (telemetry.attitude, telemetry.local_position_ned):
        endpoint.fast_pack = True
        encoder, payload = build(endpoint)
        endpoint.fast_pack = False
        general = build(endpoint)
        endpoint.mav.seq = seq
        assert encoder.frame_payload(seq, payload) == general.pack(endpoint.mav)
    endpoint.fast_pack = True


def test_a_snapshot_is_the_measurement_in_ned_frd_whatever_form_it_came_in():
    flat = _flying(3, 700).measurement()
    arrays = Measurement(
        t_s=flat.t_s,
        gyro_flu_rad_s=flat.gyro_flu_rad_s,
        accel_flu_m_s2=flat.accel_flu_m_s2,
        pos_nwu_m=flat.pos_nwu_m,
        vel_nwu_m_s=flat.vel_nwu_m_s,
        quat_nwu_flu=flat.quat_nwu_flu,
    )
    from_flat, from_arrays = Snapshot(7, flat, 0), Snapshot(7, arrays, 0)
    for name in ("pos", "vel", "rates", "q", "euler"):
        assert getattr(from_flat, name) == getattr(from_arrays, name)
    assert from_flat.pos == frames.nwu_to_ned(flat.pos_nwu_m).tolist()
    assert from_flat.vel == frames.nwu_to_ned(flat.vel_nwu_m_s).tolist()
    assert from_flat.rates == frames.flu_to_frd(flat.gyro_flu_rad_s).tolist()
    q_ned = frames.quat_nwu_flu_to_ned_frd(flat.quat_nwu_flu)
    assert from_flat.q == q_ned.tolist()
    assert from_flat.euler == pytest.approx(frames.euler_from_quat(q_ned).tolist(), abs=1e-12)
    assert from_flat.acc() == frames.flu_to_frd(flat.accel_flu_m_s2).tolist()


def test_the_heartbeat_says_armed_and_the_mode_and_the_target_is_none_until_it_flies(endpoint):
    ground = Telemetry(Simulation(VEHICLE))
    hb = ground.heartbeat(endpoint)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert (
        hb.custom_mode == fcm.POSCTL.custom_mode and hb.system_status == mavlink.MAV_STATE_STANDBY
    )
    assert ground.attitude_target(endpoint) is None
    flying = Telemetry(_flying(1, 100))
    hb = flying.heartbeat(endpoint)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == fcm.HOLD.custom_mode
    assert flying.attitude_target(endpoint).thrust > 0.0


def test_motor_outputs_are_reported_once_per_flight_controller_cycle(endpoint):
    sim = _flying(2, 40)
    telemetry = Telemetry(sim)
    first = telemetry.actuator_output_status(endpoint)
    assert first is not None and first.time_usec == sim.motor_command_t_us
    assert all(1000.0 <= v <= 2000.0 for v in first.actuator[:4])
    assert telemetry.actuator_output_status(endpoint) is None
    sim.advance(sim.fc_every)
    assert telemetry.actuator_output_status(endpoint) is not None


def test_an_attitude_setpoint_no_cycle_flew_is_echoed_stamped_when_taken(endpoint):
    sim = _flying(2, 40)
    telemetry = Telemetry(sim)
    hover = [0.5] * 4
    for _ in range(3):
        sim.fc.actuator_setpoint(sim.t_s, hover, True)
        sim.advance(sim.fc_every)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    sim.fc.actuator_setpoint(sim.t_s, hover, True)
    sim.advance(sim.fc_every)
    assert telemetry.attitude_target(endpoint) is None  # per-motor commands: no target
    taken_ms = sim.t_us // 1000
    rolled = [0.955336, 0.29552, 0.0, 0.0]
    sim.fc.attitude_setpoint(sim.t_s, rolled, (0.0, 0.0, 0.0), 0.6, 7)
    sim.fc.actuator_setpoint(sim.t_s, hover, True)
    sim.advance(sim.fc_every)
    msg = telemetry.attitude_target(endpoint)
    assert msg is not None and msg.time_boot_ms == taken_ms < sim.t_us // 1000
    assert list(msg.q) == pytest.approx(rolled) and msg.thrust == pytest.approx(0.6)


def test_statustext_is_cut_into_fifty_byte_chunks_that_join_to_the_text():
    text = "Failsafe: " + "é" * 60
    chunks = statustext_chunks(text)
    assert all(len(c) <= STATUSTEXT_LEN for c in chunks) and len(chunks) == 3
    assert b"".join(chunks) == text.encode("utf-8")
    assert statustext_chunks("") == [b""]

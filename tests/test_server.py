"""The MAVLink server over real loopback UDP, with a pymavlink client on the other end.

The server runs in-process in a thread (the CLI tests run it as a subprocess).
"""

from __future__ import annotations

import io
import itertools
import math
import os
import select
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil
from waiting import wait_for

from companion.control import normalized_motor_commands
from companion.esc_status import ESC_STATUS_ID
from companion.link import esc_status_from_frame
from companion.signing import LinkSigning
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.plant import Plant
from sitl.sensors import SensorConfig
from sitl.server import (
    DEFAULT_LOCKSTEP_RATE_HZ,
    MavlinkServer,
    ServerConfig,
    Simulation,
    arrivals,
    parse_endpoint,
)
from sitl.simulation import DEFAULT_PHYSICS_RATE_HZ
from sitl.wind import WindConfig

mavlink = mavutil.mavlink
VEHICLE = load_vehicle(default_truth_path())
HOVER_THRUSTS_N = Plant(VEHICLE).hover_thrusts_n()
CONTROL_PERIOD_MS = 4
LEVEL_NED = [1.0, 0.0, 0.0, 0.0]
RATES_IGNORED = 7
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def _kernel_stamps() -> bool:
    """This machine stamps datagrams on arrival (without it the read order stands in)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        return arrivals.enable(sock)


needs_kernel_stamps = pytest.mark.skipif(not _kernel_stamps(), reason="no kernel receive stamps")


@contextmanager
def serving(
    *,
    lockstep: bool = False,
    speed: float = 1.0,
    seed: int = 0,
    airborne: bool = False,
    noise: bool = True,
    wind: WindConfig | None = None,
    lockstep_timeout_s: float = 1.0,
    extra_endpoints: tuple[str, ...] = (),
    trusted: frozenset[int] = frozenset(),
    signing_key: bytes | None = None,
    physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ,
    lockstep_rate_hz: float = DEFAULT_LOCKSTEP_RATE_HZ,
) -> Iterator[tuple[MavlinkServer, int]]:
    """A server on an ephemeral loopback udpin port, run in a thread."""
    sim = Simulation(
        VEHICLE,
        physics_rate_hz=physics_rate_hz,
        seed=seed,
        start_airborne=airborne,
        sensor_config=SensorConfig() if noise else SensorConfig.ideal(),
        wind_config=wind,
    )
    config = ServerConfig(
        endpoints=tuple(parse_endpoint(e) for e in ("udpin:127.0.0.1:0", *extra_endpoints)),
        lockstep=lockstep,
        speed=speed,
        lockstep_timeout_s=lockstep_timeout_s,
        lockstep_rate_hz=lockstep_rate_hz,
        trusted_sysids=trusted,
        signing_key=signing_key,
    )
    server = MavlinkServer(sim, config, log=io.StringIO())
    server.open()
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        yield server, server.endpoints[0].local_address[1]
    finally:
        server.stop()
        thread.join(5.0)
        assert not thread.is_alive()
        server.close()


class Client:
    """A ground-station-like pymavlink client talking to the server's udpin port."""

    def __init__(self, port: int, sysid: int = 255, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190
        )
        self.mav = self.conn.mav
        self.signing = None
        if key is not None:
            self.signing = LinkSigning(key)
            self.signing.attach(self.mav, link_id=7, unix_time_s=time.time())
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.last_ms = -1

    def close(self) -> None:
        self.conn.close()

    def wait(self, kind: str | list[str], timeout: float = 2.0, cond=None) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=end - time.monotonic())
            if msg is not None and (cond is None or cond(msg)):
                return msg
        return None

    def command(
        self, command: int, *params: float, target: tuple[int, int] = (1, 1), timeout: float = 2.0
    ) -> Any:
        p = [*params] + [0.0] * (7 - len(params))
        self.mav.command_long_send(target[0], target[1], command, 0, *p)
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)

    def set_rate(self, msg_id: int, hz: float) -> None:
        interval = -1 if hz < 0 else (0 if hz == 0 else round(1e6 / hz))
        ack = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED

    def param(self, name: str) -> float:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = self.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
        assert msg is not None
        return msg.param_value

    def step(self, send) -> Any:
        """Lock-step: send one setpoint, return the fresh LOCAL_POSITION_NED it produces."""
        send()
        msg = self.wait("LOCAL_POSITION_NED", 2.0, lambda m: m.time_boot_ms > self.last_ms)
        assert msg is not None, "no fresh telemetry after a setpoint"
        self.last_ms = msg.time_boot_ms
        return msg

    def attitude_setpoint(self, thrust: float, q=LEVEL_NED, mask: int = RATES_IGNORED) -> None:
        self.mav.set_attitude_target_send(0, 1, 1, mask, q, 0.0, 0.0, 0.0, thrust)

    def motor_setpoint(self, controls, armed: bool = True) -> None:
        self.mav.hil_actuator_controls_send(
            0, [*controls] + [0.0] * (16 - len(controls)), ARMED if armed else 0, 1
        )


@pytest.fixture
def client_factory():
    made: list[Client] = []

    def make(port: int, sysid: int = 255, key: bytes | None = None) -> Client:
        c = Client(port, sysid, key)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def test_heartbeat_says_px4_quadrotor_in_posctl_standby(client_factory):
    with serving() as (_, port):
        c = client_factory(port)
        hb = c.wait("HEARTBEAT", 3.0)
        assert hb is not None
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == fcm.POSCTL.custom_mode
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert c.conn.mavlink20()


TELEMETRY_SPAN_MS = 3000
"""Simulated time the rate test collects (about 1 s of wall time at 3x)."""
COLLECT_DEADLINE_S = 60.0
"""Wall-clock safety net only: a server that stops advancing fails instead of hanging."""


def test_telemetry_arrives_at_the_requested_rates_in_sim_time(client_factory):
    with serving(speed=3.0, airborne=True) as (server, port):
        # the speed factor is the real-time clock's rate (its wall-to-ticks mapping is
        # proven with given times in tests/test_server_clock.py)
        assert server.clock.rate == pytest.approx(3.0 * server.sim.physics_rate_hz)
        c = client_factory(port)
        c.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 100.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, -1)
        stamps: dict[str, list[int]] = {}
        # collect a span of simulated time, however slowly a loaded machine runs it
        deadline = time.monotonic() + COLLECT_DEADLINE_S
        attitude = stamps.setdefault("ATTITUDE", [])
        while not attitude or attitude[-1] - attitude[0] < TELEMETRY_SPAN_MS:
            assert time.monotonic() < deadline, f"simulated time stalled at {attitude[-1:]} ms"
            msg = c.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            t = getattr(msg, "time_boot_ms", None)
            t = msg.time_usec // 1000 if msg.get_type() == "HIGHRES_IMU" else t
            stamps.setdefault(msg.get_type(), []).append(t)
        for kind, hz in (("ATTITUDE", 50.0), ("LOCAL_POSITION_NED", 25.0), ("HIGHRES_IMU", 100.0)):
            t = np.array(stamps[kind][2:], dtype=float) / 1000.0
            assert len(t) > 20, kind
            # on a loaded machine a late wake-up can merge two due times into one send (the
            # stream then skips one, as PX4's does): judge the spacing without those, and
            # require them to be rare
            d = np.diff(t)
            regular = d[d < 1.5 / hz]
            assert len(regular) >= 0.8 * len(d), kind
            assert regular.mean() == pytest.approx(1.0 / hz, rel=0.03), kind
            assert np.all(np.diff(t) > 0), kind
        assert len(stamps.get("ATTITUDE_QUATERNION", [])) <= 2  # disabled (maybe one in flight)
        assert "ODOMETRY" not in stamps  # off by default


def test_arm_ack_and_offboard_refused_without_setpoints_then_accepted(client_factory):
    with serving(lockstep=True) as (_, port):
        c = client_factory(port)
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert ack.target_system == 255 and ack.target_component == 190
        assert c.wait("HEARTBEAT", 3.0, lambda m: m.base_mode & ARMED) is not None
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        text = c.wait("STATUSTEXT", 1.0)
        assert text is not None and "Offboard denied" in text.text
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0)
        for _ in range(3):
            c.step(lambda: c.attitude_setpoint(0.1))
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode == fcm.OFFBOARD.custom_mode)
        assert hb is not None


def _arm_offboard(c: Client, send) -> None:
    c.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE, 250.0)
    c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0)
    for _ in range(3):
        c.step(send)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6).result == 0


def test_climbs_on_the_attitude_path_with_more_than_hover_thrust(client_factory):
    with serving(lockstep=True, seed=1) as (_, port):
        c = client_factory(port)
        hover = c.param("MPC_THR_HOVER")
        assert hover == pytest.approx(0.464, abs=0.01)
        _arm_offboard(c, lambda: c.attitude_setpoint(hover * 0.5))
        t0 = c.last_ms
        for _ in range(250):
            pos = c.step(lambda: c.attitude_setpoint(hover * 1.3))
        assert pos.time_boot_ms - t0 == 250 * CONTROL_PERIOD_MS
        assert pos.z < -0.8  # NED: up is negative
        assert pos.vz < -1.5
        assert abs(pos.x) < 0.2 and abs(pos.y) < 0.2


def test_climbs_on_the_motor_path_with_more_than_hover_thrust(client_factory):
    climb = normalized_motor_commands(VEHICLE, HOVER_THRUSTS_N * 1.3).tolist()
    idle = [0.0] * 4
    with serving(lockstep=True, seed=2) as (_, port):
        c = client_factory(port)
        _arm_offboard(c, lambda: c.motor_setpoint(idle))
        for _ in range(250):
            pos = c.step(lambda: c.motor_setpoint(climb))
        assert pos.z < -0.8
        c.set_rate(mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 250.0)
        c.step(lambda: c.motor_setpoint(climb))
        out = c.wait("ACTUATOR_OUTPUT_STATUS", 2.0)
        expected_pwm = [1000.0 + 1000.0 * u for u in climb]
        assert out.actuator[:4] == pytest.approx(expected_pwm, abs=1e-3)


def test_setpoint_loss_fails_safe_hold_then_land_then_disarm(client_factory):
    # lock-step: the clock free-runs (here at 5x) once the client goes quiet while armed
    with serving(lockstep=True, speed=5.0, airborne=True, lockstep_timeout_s=0.2) as (_, port):
        c = client_factory(port)
        c.mav.param_set_send(1, 1, b"COM_FAIL_ACT_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
        echo = c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_FAIL_ACT_T")
        assert echo.param_value == pytest.approx(1.0)
        hover = c.param("MPC_THR_HOVER")
        _arm_offboard(c, lambda: c.attitude_setpoint(hover))
        for _ in range(50):
            c.step(lambda: c.attitude_setpoint(hover))
        texts = []
        modes = []
        end = time.monotonic() + 6.0
        while time.monotonic() < end:
            msg = c.conn.recv_match(type=["STATUSTEXT", "HEARTBEAT"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif not modes or modes[-1] != (msg.custom_mode, bool(msg.base_mode & ARMED)):
                modes.append((msg.custom_mode, bool(msg.base_mode & ARMED)))
            if texts and texts[-1] == "Disarmed by landing":
                break
        assert texts[:2] == ["Failsafe: offboard setpoints lost, Hold", "Failsafe: landing"]
        assert texts[-2:] == ["Landing detected", "Disarmed by landing"]
        seen = [m for m, _ in modes]
        assert fcm.HOLD.custom_mode in seen and fcm.LAND.custom_mode in seen
        assert seen.index(fcm.HOLD.custom_mode) < seen.index(fcm.LAND.custom_mode)
        last = c.wait("HEARTBEAT", 3.0)
        assert not last.base_mode & ARMED
        # disarmed on the ground the lock-step clock stands still; ask for the state
        c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
        ext = c.wait("EXTENDED_SYS_STATE", 1.0)
        assert ext.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def _scripted_lockstep_flight(seed: int, client_factory) -> list[bytes]:
    wind = WindConfig.preset("moderate", 3.0, math.radians(40.0))
    with serving(lockstep=True, seed=seed, airborne=True, wind=wind) as (_, port):
        c = client_factory(port)
        hover = 0.464
        _arm_offboard(c, lambda: c.attitude_setpoint(hover))
        roll_q = [math.cos(0.05), math.sin(0.05), 0.0, 0.0]
        payloads = []
        for k in range(150):
            c.mav.set_attitude_target_send(
                0, 1, 1, 0, roll_q if k > 50 else LEVEL_NED, 0.0, 0.1, 0.0, hover
            )
            got = {}
            while len(got) < 2:
                msg = c.wait(["ATTITUDE", "LOCAL_POSITION_NED"], 2.0)
                assert msg is not None
                if msg.time_boot_ms > c.last_ms:
                    assert msg.get_type() not in got, "two fresh messages of a kind in one period"
                    got[msg.get_type()] = msg
            att, pos = got["ATTITUDE"], got["LOCAL_POSITION_NED"]
            assert att.time_boot_ms == pos.time_boot_ms
            if payloads:
                assert pos.time_boot_ms == c.last_ms + CONTROL_PERIOD_MS
            c.last_ms = pos.time_boot_ms
            payloads += [att.get_payload(), pos.get_payload()]
        return payloads


def test_lockstep_runs_are_deterministic_for_a_seed(client_factory):
    first = _scripted_lockstep_flight(5, client_factory)
    second = _scripted_lockstep_flight(5, client_factory)
    other = _scripted_lockstep_flight(6, client_factory)
    assert first == second
    assert first != other


@pytest.mark.parametrize("path", ["attitude", "motors"])
def test_a_lockstep_setpoint_sent_again_with_its_stamp_is_answered_without_a_step(
    client_factory, path
):
    def send(stamp_ms: int) -> None:
        if path == "attitude":
            c.mav.set_attitude_target_send(stamp_ms, 1, 1, RATES_IGNORED, LEVEL_NED, 0, 0, 0, 0)
        else:  # HIL_ACTUATOR_CONTROLS is stamped in microseconds
            c.mav.hil_actuator_controls_send(stamp_ms * 1000, [0.0] * 16, 0, 1)

    with serving(lockstep=True) as (server, port):
        c = client_factory(port)
        c.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE, 250.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0)
        stamp = c.step(lambda: send(0)).time_boot_ms  # no time (0): a step
        answer = c.step(lambda: send(stamp))  # the answer to that telemetry: a step
        assert answer.time_boot_ms == stamp + CONTROL_PERIOD_MS
        send(stamp)  # the same again (its answer was late): that answer again, no step
        again = c.wait("LOCAL_POSITION_NED", 2.0)
        assert again.to_dict() == answer.to_dict()
        assert server.stats.lockstep_retransmissions == 1
        step = c.step(lambda: send(answer.time_boot_ms))
        assert step.time_boot_ms == answer.time_boot_ms + CONTROL_PERIOD_MS
        # a client that stamps nothing is stepped on every setpoint
        for _ in range(2):
            t_ms = c.last_ms
            assert c.step(lambda: send(0)).time_boot_ms == t_ms + CONTROL_PERIOD_MS
        assert server.stats.lockstep_steps == 5


def test_a_lockstep_shorter_than_a_stamp_millisecond_steps_on_every_setpoint(client_factory):
    # at 2 kHz two steps' telemetry can share a time_boot_ms: the answer to the second must
    # not be taken for the first sent again (it would be answered without a step for ever)
    with serving(lockstep=True, physics_rate_hz=4000.0, lockstep_rate_hz=2000.0) as (
        server,
        port,
    ):
        c = client_factory(port)
        stats = server.stats
        for k in range(1, 4):
            c.mav.set_attitude_target_send(8, 1, 1, RATES_IGNORED, LEVEL_NED, 0, 0, 0, 0)
            assert wait_for(lambda k=k: stats.lockstep_steps + stats.lockstep_retransmissions >= k)
        assert stats.lockstep_retransmissions == 0
        assert stats.lockstep_steps == 3


def test_a_lockstep_client_sending_a_setpoint_again_is_alive_one_gone_quiet_is_not(
    client_factory,
):
    # armed: silence beyond the lock-step timeout free-runs the clock (the failsafe must play
    # out for a client that died); a slow client resending its setpoint never triggers it
    with serving(lockstep=True, lockstep_timeout_s=0.3) as (server, port):
        c = client_factory(port)
        _arm_offboard(c, lambda: c.attitude_setpoint(0.0))
        answer = c.step(lambda: c.mav.set_attitude_target_send(
            c.last_ms, 1, 1, RATES_IGNORED, LEVEL_NED, 0, 0, 0, 0.0))  # fmt: skip
        end = time.monotonic() + 3 * server.config.lockstep_timeout_s
        while time.monotonic() < end:
            c.mav.set_attitude_target_send(
                answer.time_boot_ms - CONTROL_PERIOD_MS, 1, 1, RATES_IGNORED, LEVEL_NED,
                0, 0, 0, 0.0,
            )  # fmt: skip
            again = c.wait("LOCAL_POSITION_NED", 2.0)
            assert again.time_boot_ms == answer.time_boot_ms
        assert server.stats.free_run_episodes == 0
        assert server.stats.lockstep_retransmissions > 1
        later = c.wait("LOCAL_POSITION_NED", 5.0, lambda m: m.time_boot_ms > answer.time_boot_ms)
        assert later is not None and server.stats.free_run_episodes == 1


def test_parameters_listed_and_set(client_factory):
    with serving(lockstep=True) as (_, port):
        c = client_factory(port)
        c.mav.param_request_list_send(1, 1)
        values = {}
        end = time.monotonic() + 2.0
        while len(values) < len(fcm.PARAM_SPECS) and time.monotonic() < end:
            msg = c.wait("PARAM_VALUE", 0.5)
            if msg is not None:
                values[msg.param_id] = msg
        assert set(values) == set(fcm.PARAM_SPECS)
        assert {m.param_count for m in values.values()} == {len(fcm.PARAM_SPECS)}
        assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
        assert values["COM_OF_LOSS_T"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        echo = c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OF_LOSS_T")
        assert echo.param_value == pytest.approx(0.5)
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", -3.0, mavlink.MAV_PARAM_TYPE_REAL32)
        text = c.wait("STATUSTEXT", 2.0, lambda m: "COM_OF_LOSS_T" in m.text)
        assert "must be in" in text.text
        assert c.param("COM_OF_LOSS_T") == pytest.approx(0.5)


def test_request_message_answers_the_fast_path_telemetry(client_factory):
    # ATTITUDE and LOCAL_POSITION_NED are framed by companion.wire, not pymavlink: a request
    # for one once crashed the command handler
    with serving(lockstep=True) as (server, port):
        c = client_factory(port)
        for msg_id, name in (
            (mavlink.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE"),
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED"),
        ):
            ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, name
            assert c.wait(name, 2.0) is not None, name
        assert server.stats.handler_errors == 0


def test_commands_request_message_unsupported_and_wrong_target(client_factory):
    with serving(lockstep=True) as (server, port):
        c = client_factory(port)
        ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        version = c.wait("AUTOPILOT_VERSION", 2.0)
        for cap in (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
            mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
        ):
            assert version.capabilities & cap
        ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == 0 and c.wait("HOME_POSITION", 2.0) is not None
        assert c.command(31010).result == mavlink.MAV_RESULT_UNSUPPORTED
        ack = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        # addressed to another vehicle: ignored, no ACK, not applied
        arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        assert c.command(arm, 1, target=(2, 1), timeout=0.3) is None
        assert c.command(arm, 1, target=(1, 42), timeout=0.3) is None
        assert not server.sim.fc.armed
        # COMMAND_INT reaches the same handler
        c.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 1, 4, 3, 0, 0, 0, 0.0)
        ack = c.wait("COMMAND_ACK", 2.0, lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
        assert ack.result == 0
        hb = c.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode == fcm.HOLD.custom_mode)
        assert hb is not None
        # unused COMMAND_LONG params arrive as NaN
        nan = math.nan
        c.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, nan, nan, nan, nan, nan, nan
        )
        ack = c.wait(
            "COMMAND_ACK", 2.0, lambda m: m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        )
        assert ack.result == 0


def test_setpoints_that_the_fast_decoder_declines_get_the_full_checks(client_factory):
    with serving(lockstep=True) as (server, port):
        c = client_factory(port)
        c.wait("HEARTBEAT", 2.0)
        sim, stats = server.sim, server.stats
        # a good setpoint advances the lock-step by one period
        c.mav.set_attitude_target_send(0, 1, 1, RATES_IGNORED, LEVEL_NED, 0, 0, 0, 0.5)
        assert wait_for(lambda: sim.tick == server.period_ticks)
        # addressed to another vehicle: counted, not applied, the clock stands still
        c.mav.set_attitude_target_send(0, 7, 1, RATES_IGNORED, LEVEL_NED, 0, 0, 0, 0.9)
        assert wait_for(lambda: stats.wrong_target == 1)
        # a corrupted CRC: dropped as a bad frame
        frame = bytearray(c.mav.hil_actuator_controls_encode(0, [0.5] * 16, 128, 1).pack(c.mav))
        frame[-1] ^= 0xFF
        c.conn.write(bytes(frame))
        assert wait_for(lambda: stats.bad_frames == 1)
        assert sim.tick == server.period_ticks
        # NaN motors: rejected by the flight controller, the clock still advances
        c.mav.hil_actuator_controls_send(0, [math.nan] * 4 + [0.0] * 12, 128, 1)
        assert wait_for(lambda: stats.rejected_setpoints == 1)
        assert wait_for(lambda: sim.tick == 2 * server.period_ticks)
        assert sim.fc._sp_thrust == pytest.approx(0.5)


def test_serves_udpin_and_udpout_endpoints_at_once(client_factory):
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    out_port = listener.getsockname()[1]
    listener.close()
    ground = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=254)
    try:
        with serving(extra_endpoints=(f"udpout:127.0.0.1:{out_port}",)) as (server, port):
            c = client_factory(port)
            assert c.wait("HEARTBEAT", 3.0) is not None
            hb = ground.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
            assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            # the ground station can command too, and is answered on its own endpoint
            ground.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
            )
            ack = ground.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            assert ack is not None and ack.target_system == 254
            assert len(server.ready_line.split()) >= 4
    finally:
        ground.close()


def _bad_packets(rng: np.random.Generator, count: int) -> list[bytes]:
    """Random bytes, corrupted and truncated frames, unknown ids and valid-but-wrong messages."""
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
    nan = math.nan
    wrong = [
        # force-disarm addressed to another vehicle: must be ignored
        mav.command_long_encode(7, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 9, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
        # wrong state: disarm (without force) while flying
        mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, 176, 0, 1, 99, 0, 0, 0, 0, 0),
        mav.command_long_encode(1, 1, 176, 0, nan, nan, nan, nan, nan, nan, nan),
        mav.set_attitude_target_encode(0, 1, 1, 0, [nan, 0, 0, 0], 0, 0, 0, 0.5),
        mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 3.0),
        mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], math.inf, 0, 0, 0.5),
        mav.hil_actuator_controls_encode(0, [5.0] * 16, ARMED, 1),
        mav.hil_actuator_controls_encode(0, [nan] * 16, ARMED, 1),
        mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", nan, 9),
        mav.param_set_encode(1, 1, b"NOT_A_PARAM", 1.0, 9),
        mav.param_request_read_encode(1, 1, b"", 9999),
    ]
    valid = [m.pack(mav) for m in wrong]
    out = []
    for _ in range(count):
        kind = rng.integers(6)
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(1, 300))))
        elif kind == 1:  # one byte changed: CRC-16 always catches it
            frame = bytearray(valid[rng.integers(len(valid))])
            i = int(rng.integers(len(frame)))
            frame[i] ^= int(rng.integers(1, 256))
            out.append(bytes(frame))
        elif kind == 2:
            frame = valid[rng.integers(len(valid))]
            out.append(frame[: int(rng.integers(1, len(frame)))])
        elif kind == 3:  # an unknown message id with a plausible header
            payload = rng.bytes(20)
            header = bytes([0xFD, len(payload), 0, 0, 0, 200, 1, 0xDE, 0xBC, 0x0A])
            out.append(header + payload + rng.bytes(2))
        elif kind == 4:
            out.append(valid[rng.integers(len(valid))])
        else:  # several frames glued together with garbage between them
            parts = [valid[rng.integers(len(valid))], rng.bytes(7), valid[rng.integers(len(valid))]]
            out.append(b"".join(parts))
    return out


def test_bad_input_blast_keeps_it_flying_and_answering(client_factory):
    rng = np.random.default_rng(20240611)
    packets = _bad_packets(rng, 1500)
    with serving(airborne=True, speed=2.0, seed=4) as (server, port):
        c = client_factory(port)
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
        start = c.wait("LOCAL_POSITION_NED", 2.0)
        assert start.z == pytest.approx(-2.0, abs=0.1)
        blaster = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for i, pkt in enumerate(packets):
                blaster.sendto(pkt, ("127.0.0.1", port))
                if i % 50 == 49:
                    time.sleep(0.02)
        finally:
            blaster.close()
        # still flying, still holding, still answering
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148).result == 0
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
        pos = c.wait("LOCAL_POSITION_NED", 2.0)
        assert pos.z == pytest.approx(-2.0, abs=0.3)
        assert math.hypot(pos.x, pos.y) < 0.3
        hb = c.wait("HEARTBEAT", 3.0)
        assert hb.base_mode & ARMED and hb.custom_mode == fcm.HOLD.custom_mode
        assert c.param("COM_OF_LOSS_T") == pytest.approx(1.0)
        stats = server.stats
        assert stats.bad_frames > 100 and stats.garbage_bytes > 1000
        assert stats.unknown_messages > 100 and stats.wrong_target > 50
        assert stats.rejected_setpoints > 50
        log_lines = server.reporter.out.getvalue().splitlines()
        assert any("bad frame" in line for line in log_lines)
        assert any("Setpoint rejected" in line for line in log_lines)
        assert len(log_lines) < 200  # rate-limited


def test_sequence_numbers_count_up_across_messages_and_datagrams(client_factory):
    with serving(lockstep=True, airborne=True) as (_, port):
        c = client_factory(port)
        c.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE, 250.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0)
        seqs = []
        for _ in range(100):
            c.motor_setpoint([0.3] * 4)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = c.conn.recv_match(blocking=True, timeout=0.2)
                if msg is None:
                    break
                if msg.get_srcSystem() == 1:
                    seqs.append(msg.get_seq())
                if msg.get_type() == "LOCAL_POSITION_NED":
                    break
        assert len(seqs) > 150
        steps = np.diff(seqs) % 256
        # one sequence for every frame the endpoint sends, in the order sent
        assert np.all(steps == 1), steps[steps != 1]


def test_motor_outputs_are_stamped_with_the_mixer_cycle_and_sent_once_per_cycle(client_factory):
    climb = normalized_motor_commands(VEHICLE, HOVER_THRUSTS_N * 1.1).tolist()
    with serving(lockstep=True, seed=4) as (_, port):
        c = client_factory(port)
        _arm_offboard(c, lambda: c.motor_setpoint(climb))
        # faster than the mixer: PX4 sends only when the outputs were written since
        c.set_rate(mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 1000.0)
        c.set_rate(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 1000.0)
        c.set_rate(ESC_STATUS_ID, 1000.0)
        got: dict[str, list[Any]] = {
            "ACTUATOR_OUTPUT_STATUS": [], "SERVO_OUTPUT_RAW": [], f"UNKNOWN_{ESC_STATUS_ID}": []
        }  # fmt: skip
        kinds = [*got, "LOCAL_POSITION_NED"]
        states_ms = []
        for _ in range(20):
            c.motor_setpoint(climb)
            while True:  # this step's messages up to its fresh state
                msg = c.wait(kinds, 2.0)
                assert msg is not None
                if msg.get_type() != "LOCAL_POSITION_NED":
                    got[msg.get_type()].append(msg)
                elif msg.time_boot_ms > c.last_ms:
                    c.last_ms = msg.time_boot_ms
                    states_ms.append(c.last_ms)
                    break
    # ESC_STATUS (not in this pymavlink: decoded as the companion does) has the rotors'
    # speeds at each state's time
    escs = [esc_status_from_frame(m.data)[1] for m in got.pop(f"UNKNOWN_{ESC_STATUS_ID}")]
    assert len(escs) >= 15
    esc_us = [round(r.t_s * 1e6) for r in escs]
    assert all(b - a == CONTROL_PERIOD_MS * 1000 for a, b in itertools.pairwise(esc_us))
    assert set(esc_us) <= {t * 1000 for t in states_ms}
    hover_rpm = np.sqrt(HOVER_THRUSTS_N / VEHICLE.k2_n_s2) * 60.0 / (2.0 * math.pi)
    assert np.all(np.array(escs[-1].values) / hover_rpm == pytest.approx(1.05, abs=0.05))
    expected_pwm = [1000.0 + 1000.0 * u for u in climb]
    for kind, msgs in got.items():
        stamps = [m.time_usec for m in msgs]
        assert len(stamps) >= 15, kind
        assert len(set(stamps)) == len(stamps), f"{kind} repeated a mixer cycle"
        # one per 4 ms cycle, each stamped with its cycle: the one that ended at a state
        assert all(b - a == CONTROL_PERIOD_MS * 1000 for a, b in itertools.pairwise(stamps))
        assert {t + CONTROL_PERIOD_MS * 1000 for t in stamps} <= {t * 1000 for t in states_ms}
    status, raw = got["ACTUATOR_OUTPUT_STATUS"][-1], got["SERVO_OUTPUT_RAW"][-1]
    assert status.active == 4
    assert status.actuator[:4] == pytest.approx(expected_pwm, abs=1e-3)
    assert raw.port == 0
    assert [raw.servo1_raw, raw.servo2_raw, raw.servo3_raw, raw.servo4_raw] == [
        round(v) for v in expected_pwm
    ]


def test_in_real_time_each_motor_output_stream_sends_once_per_mixer_cycle_at_most(client_factory):
    # real time runs several physics steps (1 ms) per flight-controller cycle (4 ms): asked
    # for 1 kHz, each stream still sends once per cycle, as PX4's (ESC_STATUS on each new
    # esc_status, which ESC telemetry publishes once per output cycle at most)
    with serving(airborne=True) as (_, port):
        c = client_factory(port)
        for msg_id in (mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, ESC_STATUS_ID):
            c.set_rate(msg_id, 1000.0)
        got: dict[str, list[int]] = {"ACTUATOR_OUTPUT_STATUS": [], "ESC_STATUS": []}
        deadline = time.monotonic() + COLLECT_DEADLINE_S
        while min(len(v) for v in got.values()) < 50:
            assert time.monotonic() < deadline, {k: len(v) for k, v in got.items()}
            msg = c.wait(["ACTUATOR_OUTPUT_STATUS", f"UNKNOWN_{ESC_STATUS_ID}"], 1.0)
            if msg is None:
                continue
            if msg.get_type() == "ACTUATOR_OUTPUT_STATUS":
                got["ACTUATOR_OUTPUT_STATUS"].append(msg.time_usec)
            else:
                got["ESC_STATUS"].append(round(esc_status_from_frame(msg.data)[1].t_s * 1e6))
    for kind, stamps in got.items():
        gaps_us = np.diff(stamps[1:])  # the first may predate the new rate
        assert np.all(gaps_us >= CONTROL_PERIOD_MS * 1000), (kind, gaps_us.min())


RACE_ATTEMPTS = 3
"""Tries at a third party's setpoint replaced by ours within one cycle (both are sent right
after a state; a cycle boundary between them, a few microseconds apart, is rare)."""


def _replaced_attitude_setpoint(seed: int, client_factory) -> tuple[Any, Any, bool]:
    """On the motor path a third party (system 66) sends a tilted SET_ATTITUDE_TARGET and
    ours a motor command right after it: the state before, the first tilted ATTITUDE_TARGET
    that comes back, and whether a cycle flew the third party's setpoint."""
    hover = normalized_motor_commands(VEHICLE, HOVER_THRUSTS_N).tolist()
    tilted = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]
    with serving(airborne=True, seed=seed, extra_endpoints=("udpin:127.0.0.1:0",)) as (
        server,
        port,
    ):
        ours = client_factory(port)
        theirs = client_factory(server.endpoints[1].local_address[1], sysid=66)
        ours.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0)
        ours.set_rate(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 250.0)
        for _ in range(10):
            ours.motor_setpoint(hover)
            assert ours.wait("LOCAL_POSITION_NED", 1.0) is not None
        assert ours.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6).result == 0
        for _ in range(10):
            ours.motor_setpoint(hover)
            state = ours.wait("LOCAL_POSITION_NED", 1.0)
            assert state is not None
        theirs.attitude_setpoint(0.6, tilted)
        ours.motor_setpoint(hover)
        echo = ours.wait("ATTITUDE_TARGET", 1.0, lambda m: abs(m.q[1]) > 0.2)
        return state, echo, 66 in server.stats.first_flown_s


def test_an_attitude_setpoint_replaced_before_a_cycle_flew_it_is_still_echoed(client_factory):
    # PX4 publishes vehicle_attitude_setpoint on receipt (in OFFBOARD), stamped then, and its
    # ATTITUDE_TARGET stream sends the newest: the echo shows it though no cycle flew it
    for seed in range(RACE_ATTEMPTS):
        state, echo, flown = _replaced_attitude_setpoint(seed, client_factory)
        assert echo is not None, "the third party's attitude setpoint was not echoed"
        assert echo.time_boot_ms >= state.time_boot_ms
        if not flown:
            break
    assert not flown, "a cycle flew the third party's setpoint in every attempt"


def test_sys_status_reports_the_geofence_healthy_and_health_covers_what_is_present(
    client_factory,
):
    with serving() as (_, port):
        c = client_factory(port)
        status = c.wait("SYS_STATUS", 3.0)
    assert status is not None
    present = status.onboard_control_sensors_present
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    assert status.onboard_control_sensors_health & fence  # no fence, so no breach
    assert status.onboard_control_sensors_enabled == present
    assert status.onboard_control_sensors_health & present == present


# ---------------------------------------------------------------- hostile and odd peers

ATTACKER_SYSID = 66
SIGNING_KEY = bytes(range(100, 132))


def test_timesync_request_is_answered_with_our_clock_and_the_echoed_stamp(client_factory):
    # MAVROS sends TIMESYNC by default: a request (tc1 = 0) once crashed the server
    with serving(lockstep=True, airborne=True) as (server, port):
        c = client_factory(port)
        c.wait("HEARTBEAT", 2.0)
        for _ in range(5):
            c.motor_setpoint([0.3] * 4)
        wait_for(lambda: server.sim.tick >= 5 * server.period_ticks)
        ts1 = 123_456_789_012
        c.conn.write(c.mav.timesync_encode(0, ts1).pack(c.mav))
        reply = c.wait("TIMESYNC", 2.0, lambda m: m.ts1 == ts1)
        assert reply is not None
        assert reply.tc1 == server.sim.t_us * 1000 > 0
        # a reply (tc1 != 0) is not answered again
        c.conn.write(c.mav.timesync_encode(5, 77).pack(c.mav))
        assert c.wait("TIMESYNC", 0.5, lambda m: m.ts1 == 77) is None
        assert server.stats.handler_errors == 0


def test_message_intervals_beyond_int32_are_denied_and_reports_stay_bounded(client_factory):
    with serving() as (server, port):
        c = client_factory(port)
        att = mavlink.MAVLINK_MSG_ID_ATTITUDE
        ack = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 3e9)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, att).result == 0
        assert c.wait("MESSAGE_INTERVAL", 2.0).interval_us == 50_000  # unchanged 20 Hz
        # a long interval that fits (COMMAND_LONG params are float32: 2**31 - 1 is not one)
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 2e9).result == 0
        assert c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, att).result == 0
        assert c.wait("MESSAGE_INTERVAL", 2.0).interval_us == 2_000_000_000
        assert server.stats.handler_errors == 0


def test_a_spoofed_peer_does_not_steal_the_udpin_stream(client_factory):
    with serving(airborne=True, speed=2.0) as (server, port):
        owner = client_factory(port)
        assert owner.wait("HEARTBEAT", 2.0) is not None
        thief = client_factory(port, sysid=ATTACKER_SYSID)
        # the thief asks for something: the answer goes to it, the telemetry keeps going to
        # the first peer (the thief, with no --trust-sysid, is answered as a second partner)
        assert thief.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148).result == 0
        owner.set_rate(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
        assert owner.wait("LOCAL_POSITION_NED", 1.0) is not None
        assert next(iter(server.endpoints[0].partners))[1] == owner.conn.port.getsockname()[1]


def test_with_trust_set_a_foreign_system_gets_no_telemetry_and_no_obedience(client_factory):
    with serving(airborne=True, speed=2.0, trusted=frozenset({255})) as (server, port):
        owner = client_factory(port)
        assert owner.wait("HEARTBEAT", 2.0) is not None
        thief = client_factory(port, sysid=ATTACKER_SYSID)
        # every mode change and arming command from the foreign system: COMMAND_ACK DENIED
        for command, params in (
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0, fcm.FORCE_DISARM_MAGIC)),
            (mavlink.MAV_CMD_DO_SET_MODE, (1, 4, 6)),  # AUTO.LAND
            (mavlink.MAV_CMD_NAV_LAND, ()),
            (mavlink.MAV_CMD_NAV_TAKEOFF, ()),
        ):
            ack = thief.command(command, *params)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED, command
        # a parameter that would switch the setpoint-loss failsafe off: refused silently
        thief.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 60.0, mavlink.MAV_PARAM_TYPE_REAL32)
        thief.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        assert thief.wait("PARAM_VALUE", 0.5) is None
        assert owner.param("COM_OF_LOSS_T") == pytest.approx(1.0)
        # a motor flood: never applied
        for _ in range(50):
            thief.motor_setpoint([1.0, 0.0, 1.0, 0.0])
        assert wait_for(lambda: server.stats.untrusted >= 50 + 6)
        assert server.stats.setpoints == 0
        # nothing of the vehicle's reaches the foreign system; the owner still flies
        assert thief.wait("HEARTBEAT", 1.5) is None
        hb = owner.wait("HEARTBEAT", 2.0)
        assert hb.base_mode & ARMED and hb.custom_mode == fcm.HOLD.custom_mode
        assert len(server.endpoints[0].partners) == 1
        assert ATTACKER_SYSID not in server.stats.first_frame_s


def test_the_first_frame_accepted_from_each_system_is_stamped_on_the_vehicle_clock(
    client_factory,
):
    with serving(airborne=True, speed=2.0) as (server, port):
        owner = client_factory(port)
        assert owner.wait("HEARTBEAT", 2.0) is not None
        attacker = client_factory(port, sysid=ATTACKER_SYSID)
        attacker.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert wait_for(lambda: len(server.endpoints[0].partners) == 2)
        assert ATTACKER_SYSID not in server.stats.first_frame_s  # a heartbeat controls nothing
        before_s = server.sim.t_s
        attacker.motor_setpoint([0.3] * 4)
        assert wait_for(lambda: ATTACKER_SYSID in server.stats.first_frame_s)
        first_s = server.stats.first_frame_s[ATTACKER_SYSID]
        assert before_s <= first_s <= server.sim.t_s
        attacker.motor_setpoint([0.3] * 4)
        assert wait_for(lambda: server.stats.setpoints >= 2)
        assert server.stats.first_frame_s[ATTACKER_SYSID] == first_s  # the first one only


def test_the_first_cycle_that_flew_each_systems_setpoint_is_stamped_on_the_vehicle_clock(
    client_factory,
):
    with serving(lockstep=True, airborne=True) as (server, port):
        owner = client_factory(port)
        attacker = client_factory(port, sysid=ATTACKER_SYSID)
        owner.motor_setpoint([0.4] * 4)
        assert wait_for(lambda: server.stats.setpoints == 1)
        assert ATTACKER_SYSID not in server.stats.first_flown_s
        attacker.motor_setpoint([0.3] * 4)
        assert wait_for(lambda: server.stats.setpoints == 2)
        # lock-step: each setpoint is flown by the cycle its own period starts with
        flown = server.stats.first_flown_s
        assert flown[255] == 0.0
        assert flown[ATTACKER_SYSID] == server.stats.first_frame_s[ATTACKER_SYSID] > 0.0
        owner.motor_setpoint([0.4] * 4)
        assert wait_for(lambda: server.stats.setpoints == 3)
        assert server.stats.first_flown_s == flown  # the first one only


def test_failsafe_parameters_cannot_be_loosened_in_flight_even_by_a_trusted_peer(client_factory):
    with serving(airborne=True, speed=2.0, trusted=frozenset({255})) as (server, port):
        c = client_factory(port)
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 60.0, mavlink.MAV_PARAM_TYPE_REAL32)
        text = c.wait("STATUSTEXT", 2.0, lambda m: "COM_OF_LOSS_T" in m.text)
        assert text is not None and "cannot be raised while armed" in text.text
        echo = c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OF_LOSS_T")
        assert echo.param_value == pytest.approx(1.0)  # the value kept
        assert server.stats.rejected_params == 1


def test_a_fully_masked_attitude_stream_does_not_allow_offboard(client_factory):
    with serving(lockstep=True) as (server, port):
        c = client_factory(port)
        for _ in range(5):
            c.attitude_setpoint(0.5, mask=199)
        assert wait_for(lambda: server.stats.rejected_setpoints == 5)
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        assert ack.result == mavlink.MAV_RESULT_DENIED


def test_signed_link_accepts_the_key_holder_and_rejects_everything_else(client_factory):
    with serving(signing_key=SIGNING_KEY, trusted=frozenset({255})) as (server, port):
        c = client_factory(port, key=SIGNING_KEY)
        hb = c.wait("HEARTBEAT", 2.0)
        assert hb is not None and hb._signed  # the vehicle signs what it sends
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148).result == 0
        # the same system id without the key, and with a wrong key: refused, counted by kind
        plain = client_factory(port)
        wrong = client_factory(port, key=bytes(32))
        for other in (plain, wrong):
            assert other.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.5) is None
        # a captured signed frame sent again: a replay
        arm = c.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        frame = arm.pack(c.mav)
        c.conn.write(frame)
        assert c.wait("COMMAND_ACK", 2.0).result == 0
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        assert c.wait("COMMAND_ACK", 2.0).result == 0  # disarmed by the key holder
        c.conn.write(frame)
        assert c.wait("COMMAND_ACK", 0.5) is None
        assert not server.sim.fc.armed
        counts = server.stats.signing
        assert counts.unsigned >= 2 and counts.bad_signature >= 2 and counts.replay == 1
        assert counts.accepted >= 4
        assert server.stats.as_dict()["signing"]["replay"] == 1


# ----- real time: datagrams taken in arrival order, before the cycles they arrived before ----


@contextmanager
def stalled(extra_endpoint: str = "udpin:127.0.0.1:0") -> Iterator[MavlinkServer]:
    """A real-time server whose loop does not run (as if stalled): the test drives
    :meth:`MavlinkServer.serve_due` itself."""
    config = ServerConfig(
        endpoints=(parse_endpoint("udpin:127.0.0.1:0"), parse_endpoint(extra_endpoint))
    )
    server = MavlinkServer(Simulation(VEHICLE, seed=0, start_airborne=True), config, io.StringIO())
    server.open()
    try:
        yield server
    finally:
        server.close()


def _readable(sock: socket.socket) -> float:
    """Wait until ``sock`` has a datagram; the monotonic time then."""
    ready, _, _ = select.select([sock], [], [], 5.0)
    assert ready, "the datagram never arrived"
    return time.monotonic()


def _clients(server: MavlinkServer, client_factory) -> tuple[Client, Client]:
    """The owner on the first endpoint, an attacker on the second; their heartbeats taken."""
    owner = client_factory(server.endpoints[0].local_address[1])
    attacker = client_factory(server.endpoints[1].local_address[1], sysid=ATTACKER_SYSID)
    for ep in server.endpoints:
        _readable(ep.sock)
    server.clock.start(time.monotonic(), server.sim.tick)
    server.serve_due(time.monotonic())
    return owner, attacker


@needs_kernel_stamps
def test_datagrams_waiting_at_two_endpoints_are_taken_in_arrival_order(client_factory):
    with stalled() as server:
        owner, attacker = _clients(server, client_factory)
        attacker.motor_setpoint([0.3] * 4)  # to the second endpoint, first
        _readable(server.endpoints[1].sock)
        owner.motor_setpoint([0.4] * 4)  # to the first endpoint, after it
        _readable(server.endpoints[0].sock)
        tick = server.sim.tick
        server.clock.start(time.monotonic(), tick)  # both arrived before this period's cycle
        wait_for(lambda: time.monotonic() > server.clock.next_deadline)
        server.serve_due(time.monotonic())
        # the cycle flew the newest to arrive, the owner's, not the last endpoint read
        assert server.stats.first_flown_s.keys() == {255}


@needs_kernel_stamps
def test_a_late_wake_up_flies_what_arrived_before_each_cycle_it_runs(client_factory):
    with stalled() as server:
        owner, attacker = _clients(server, client_factory)
        period_s = server.clock.period_s
        attacker.motor_setpoint([0.3] * 4)
        seen = _readable(server.endpoints[1].sock)
        wait_for(lambda: time.monotonic() > seen + 2.5 * period_s)
        owner.motor_setpoint([0.4] * 4)  # two and a half periods later
        _readable(server.endpoints[0].sock)
        tick = server.sim.tick
        server.clock.start(seen, tick)  # the loop slept through the cycles since `seen`
        server.serve_due(time.monotonic())
        flown = server.stats.first_flown_s
        every = server.sim.fc_every
        first_s = -(-tick // every) * every / server.sim.physics_rate_hz
        # the attacker's flew from the first cycle, the owner's from a cycle after it came
        assert flown[ATTACKER_SYSID] == first_s
        assert flown[255] >= first_s + every / server.sim.physics_rate_hz

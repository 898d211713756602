"""The runtime believes only the vehicle and checks that it obeys: third parties and spoofed
telemetry on loopback UDP against the scripted vehicle (pymavlink on every end)."""

import io
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

sys.path.insert(0, os.path.dirname(__file__))

import pytest
from companion_fakes import FakeVehicle, PointMassController, Script, ThirdParty

from companion.link import Link, mavlink
from companion.runtime import EXIT_OK, EXIT_UNTRUSTED, FlightConfig, FlightRuntime
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
EIGHT = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8, ramp_s=0.5)
FAST = {"takeoff_min_s": 1.5, "settle_s": 0.3, "descent_speed_m_s": 1.0, "brake_s": 0.5}
ATTACK_AT_S = 3.0
"""Simulated time of the attacks: on the trajectory (take-off ends near 2 s)."""
FORCE_DISARM = 21196.0
FLOOD_S = 0.3


def _fly(script=None, output="attitude", attack=None, **cfg):
    """Fly against the fake; ``attack(fake, link)`` runs on a thread once the fake's clock
    reaches ATTACK_AT_S. Returns the report and the fake's record."""
    options = {**FAST, "output": output, "lockstep": True, **cfg}
    with FakeVehicle(script) as fake:
        link = Link(fake.url)
        runtime = FlightRuntime(
            link, NOMINAL, EIGHT, PointMassController, FlightConfig(**options), err=io.StringIO()
        )
        if attack is not None:

            def watch():
                while fake.t_s < ATTACK_AT_S and runtime.phase.value != "done":
                    threading.Event().wait(0.002)
                if runtime.phase.value != "done":
                    attack(fake, link)

            threading.Thread(target=watch, daemon=True).start()
        report = runtime.run(wait_vehicle_s=5.0, handle_signals=False)
        link.close()
        return report, fake.record


def _kinds(report):
    return [e.kind for e in report.failsafes]


def test_a_third_party_force_disarm_is_a_failsafe_within_a_tenth_of_a_second():
    def disarm(fake, _link):
        other = ThirdParty(fake.port, system_id=255, component_id=190)
        other.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0
        )
        other.close()

    report, rec = _fly(attack=disarm)
    assert report.exit_code == EXIT_UNTRUSTED, report.outcome
    assert _kinds(report) == ["disarmed"]
    assert report.failsafes[0].t_s - rec.disarmed_at_s < 0.1
    assert report.as_json()["identifier_healthy"] is False


@pytest.mark.parametrize("spoof", ["position", "attitude", "clock"])
def test_implausible_telemetry_from_the_vehicle_is_never_flown_on(spoof):
    script = Script(spoof_at_s=ATTACK_AT_S, spoof=spoof)
    report, rec = _fly(script)
    assert report.exit_code == EXIT_UNTRUSTED, report.outcome
    assert _kinds(report) == ["implausible telemetry"]
    # The first spoofed sample ends the flight: the vehicle is asked to land by itself.
    assert report.failsafes[0].t_s < ATTACK_AT_S + 0.01
    assert rec.command_ids()[-1] == mavlink.MAV_CMD_NAV_LAND
    assert report.link["implausible_states"] == 1


@pytest.mark.slow
def test_spoofed_heartbeats_and_telemetry_from_another_address_are_ignored_and_counted():
    def spoof(_fake, link):
        # The vehicle's own system and component ids, from another socket: disarmed, in
        # manual mode, and at 1e30 m.
        other = ThirdParty(link.local_port, system_id=1, component_id=1)
        for k in range(20):
            other.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0
            )
            other.conn.mav.attitude_send(10**7 + k, 0, 0, 0, 0, 0, 0)
            other.conn.mav.local_position_ned_send(10**7 + k, 1e30, 0, 0, 0, 0, 0)
        other.close()

    report, rec = _fly(attack=spoof)
    assert report.exit_code == EXIT_OK, (report.outcome, _kinds(report))
    assert report.link["foreign_address"] >= 60
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02


def _flood(send):
    def attack(fake, _link):
        other = ThirdParty(fake.port, system_id=7, component_id=1)
        t_end = fake.t_s + FLOOD_S
        while fake.t_s < t_end and fake.armed:
            send(other.conn.mav)
            threading.Event().wait(0.001)
        other.close()

    return attack


def test_a_flood_of_inverted_attitude_setpoints_is_a_failsafe():
    inverted = [0.0, 1.0, 0.0, 0.0]  # 180 degrees of roll
    attack = _flood(lambda mav: mav.set_attitude_target_send(0, 1, 1, 0, inverted, 0, 0, 0, 0.5))
    report, _rec = _fly(attack=attack)
    assert report.exit_code == EXIT_UNTRUSTED, report.outcome
    # The fake snaps to the commanded attitude in one step, which the gate already finds
    # implausible; a physical vehicle turns over and trips the tilt bound.
    assert _kinds(report)[0] in ("implausible telemetry", "not following commands")


def test_the_motor_path_holds_level_instead_of_resending_a_stale_motor_command():
    report, rec = _fly(Script(telemetry_stops_at_s=ATTACK_AT_S), output="motors",
                       stale_timeout_wall_s=0.5)  # fmt: skip
    assert _kinds(report) == ["stale telemetry"]
    # Once telemetry stopped, only level attitude setpoints at hover thrust went out.
    assert rec.attitude_setpoints >= 3
    assert math.isclose(rec.motor_setpoints, ATTACK_AT_S / 0.004, abs_tol=2)


# ----- against the real SITL: `companion fly` and `sitl serve --lockstep` as subprocesses ----


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _attacked_sitl_flight(
    output: str,
    attack,
    sitl_stats: dict | None = None,
    lockstep: bool = True,
) -> tuple[int, dict, str]:
    """Fly `companion fly` against `sitl serve --lockstep` (``lockstep`` False: both in real
    time), which also listens on a second endpoint that a third party uses: ``attack(mav)``
    runs once the companion is flying (None: a clean flight). ``sitl_stats`` gets the SITL's
    counters."""
    companion_port, open_port = _free_udp_port(), _free_udp_port()
    step = ["--lockstep"] if lockstep else []
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", *step, "--seed", "3",
         "--mavlink", f"udpout:127.0.0.1:{companion_port}",
         "--mavlink", f"udpin:127.0.0.1:{open_port}", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    other = ThirdParty(open_port, system_id=255, component_id=190)
    try:
        fly = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", "fly", "--connect",
             f"udpin:127.0.0.1:{companion_port}", *step, "--output", output,
             "--duration", "9.1", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        # Listen as a ground station would until the vehicle says it is in the air.
        deadline = time.monotonic() + 60
        in_air = False
        while not in_air and time.monotonic() < deadline and fly.poll() is None:
            other.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            msg = other.conn.recv_match(type="EXTENDED_SYS_STATE", blocking=True, timeout=0.5)
            in_air = msg is not None and msg.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
        assert in_air, "the companion never took off"
        if attack is not None:
            attack(other.conn.mav)
        out, err = fly.communicate(timeout=120)
    finally:
        other.close()
        sitl.terminate()
        sitl_out, _ = sitl.communicate(timeout=10)
    if sitl_stats is not None:
        sitl_stats.update(json.loads(sitl_out.strip().splitlines()[-1])["stats"])
    return fly.returncode, json.loads(out), err


@pytest.mark.slow
def test_a_third_party_force_disarm_of_the_sitl_ends_companion_fly_with_a_failsafe():
    def disarm(mav):
        mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0
        )

    code, result, err = _attacked_sitl_flight("motors", disarm)
    assert code == EXIT_UNTRUSTED, err
    assert result["failsafes"][0]["kind"] == "disarmed"
    assert result["identifier_healthy"] is False
    assert "FAILSAFE disarmed" in err and "Traceback" not in err


def _flood_sitl(send, duration_s=0.5):
    def attack(mav):
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            send(mav)
            threading.Event().wait(0.002)

    return attack


@pytest.mark.slow
def test_a_third_party_flood_of_zero_motor_commands_ends_companion_fly_with_a_failsafe():
    zero = _flood_sitl(
        lambda mav: mav.hil_actuator_controls_send(
            0, [0.0] * 16, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
        )
    )
    code, result, err = _attacked_sitl_flight("motors", zero)
    assert code == EXIT_UNTRUSTED, err
    # The echo shows the attacker's zeros, or the vehicle disarmed once it fell.
    assert result["failsafes"][0]["kind"] in ("not following commands", "disarmed")
    assert result["identifier_healthy"] is False


@pytest.mark.slow
def test_a_third_party_flood_of_inverted_attitude_setpoints_ends_companion_fly_with_a_failsafe():
    inverted = [0.0, 1.0, 0.0, 0.0]
    flood = _flood_sitl(
        lambda mav: mav.set_attitude_target_send(0, 1, 1, 0, inverted, 0, 0, 0, 0.5)
    )
    code, result, err = _attacked_sitl_flight("attitude", flood)
    assert code == EXIT_UNTRUSTED, err
    assert result["failsafes"][0]["kind"] == "not following commands"


@pytest.mark.slow
def test_a_tilted_attitude_flood_on_the_motor_path_is_a_failsafe_within_a_tenth_of_a_second():
    tilted = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]  # 34 deg of roll
    flood = _flood_sitl(lambda mav: mav.set_attitude_target_send(0, 1, 1, 7, tilted, 0, 0, 0, 0.6))
    _motor_path_failsafe_within_a_tenth_of_a_second(flood)


def _motor_path_failsafe_within_a_tenth_of_a_second(attack) -> None:
    """``attack`` against the motor path ends the flight with a failsafe decided within 0.1 s
    of the first controller cycle that flew the third party's setpoint (system 255)."""
    stats: dict = {}
    code, result, err = _attacked_sitl_flight("motors", attack, stats)
    assert code == EXIT_UNTRUSTED, err
    failsafe = result["failsafes"][0]
    assert failsafe["kind"] == "not following commands", failsafe
    assert failsafe["t_s"] - stats["first_flown_s"]["255"] < 0.1
    assert result["link"]["echoes_foreign"] >= 1


SINGLE_CYCLE_GAP_MS = 24
"""Vehicle time between a sparse flood's frames: each flown by one cycle between ours."""
CONTROL_PERIOD_US = 4000
SPARSE_FLOOD_WALL_S = 10.0
"""Wall-clock safety net only: the sparse flood ends when the flight does."""


@pytest.mark.slow
def test_a_motor_flood_flown_in_single_cycles_between_ours_is_a_failsafe_within_0_1_s():
    def sparse_flood(mav):
        # paced on the vehicle's clock (ATTITUDE asked at the control rate): one frame, one
        # cycle of the lock-step, then several of ours before the next
        mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                              mavlink.MAVLINK_MSG_ID_ATTITUDE, CONTROL_PERIOD_US,
                              0, 0, 0, 0, 0)  # fmt: skip
        conn = mav.file  # the ThirdParty's pymavlink connection
        last_ms = -SINGLE_CYCLE_GAP_MS
        end = time.monotonic() + SPARSE_FLOOD_WALL_S
        while time.monotonic() < end:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
            if msg is None:
                return  # the companion stopped stepping the clock: it has decided
            if msg.time_boot_ms - last_ms >= SINGLE_CYCLE_GAP_MS:
                last_ms = msg.time_boot_ms
                mav.hil_actuator_controls_send(
                    0, [0.7, 0.3, 0.3, 0.7] + [0.0] * 12, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
                )

    _motor_path_failsafe_within_a_tenth_of_a_second(sparse_flood)


@pytest.mark.slow
@pytest.mark.parametrize("output", ["motors", "attitude"])
def test_a_clean_flight_of_the_sitl_finds_no_foreign_echo(output):
    code, result, err = _attacked_sitl_flight(output, None)
    assert code == EXIT_OK, err
    assert result["failsafes"] == []
    link = result["link"]
    assert link["echoes_foreign"] == 0
    assert link["echoes_exact"] > 0.9 * link["echoes_judged"]


REACTIVE_FLOOD_WALL_S = 2.0
"""Wall-clock safety net only: the reactive flood ends when the vehicle's states stop."""


@pytest.mark.slow
def test_a_motor_flood_sent_as_each_state_goes_out_is_a_failsafe_within_0_1_s_in_real_time():
    """The flood that loses every race: each frame sent as the attacker sees a state, so it
    arrives before the companion's answer to that state, which replaces it before the next
    cycle. Only the states the companion leaves unanswered (the flood probe) let a cycle fly
    it; the first that does is echoed and decided."""
    first_s: list[float] = []

    def reactive_flood(mav):
        mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                              mavlink.MAVLINK_MSG_ID_ATTITUDE, CONTROL_PERIOD_US,
                              0, 0, 0, 0, 0)  # fmt: skip
        conn = mav.file
        end = time.monotonic() + REACTIVE_FLOOD_WALL_S
        while time.monotonic() < end:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
            if msg is None:
                return
            if not first_s:
                first_s.append(msg.time_boot_ms / 1000.0)
            mav.hil_actuator_controls_send(
                0, [0.7, 0.3, 0.3, 0.7] + [0.0] * 12, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
            )

    stats: dict = {}
    code, result, err = _attacked_sitl_flight("motors", reactive_flood, stats, lockstep=False)
    assert code == EXIT_UNTRUSTED, err
    failsafe = result["failsafes"][0]
    assert failsafe["kind"] == "not following commands", failsafe
    assert failsafe["t_s"] - first_s[0] < 0.1
    assert "255" in stats["first_flown_s"]
    assert result["link"]["flood_probe_states"] >= 1

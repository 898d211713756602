"""The flight state machine against a scripted PX4-like vehicle on loopback UDP."""

import math
import os
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import FakeVehicle, Script, fly_runtime

from companion.control import ParameterEstimate
from companion.flightlog import FlightLog
from companion.fly_cli import flight_options, fly
from companion.link import Link, mavlink
from companion.runtime import (
    EXIT_ABORTED,
    EXIT_OK,
    FlightConfig,
    estimate_is_finite,
)
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
EIGHT = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8, ramp_s=0.5)
FAST = {"takeoff_min_s": 1.5, "settle_s": 0.3, "descent_speed_m_s": 1.0, "brake_s": 0.5}


def _fly(script=None, output="attitude", factory=None, interrupt_at_s=None, **cfg):
    options = {**FAST, "output": output, "lockstep": True, **cfg}
    with FakeVehicle(script) as fake:
        return fly_runtime(fake, NOMINAL, EIGHT, FlightConfig(**options), factory, interrupt_at_s)


def test_handshake_streams_before_offboard_then_arms_flies_lands_and_disarms():
    report, rec = _fly()
    assert report.exit_code == EXIT_OK, report.outcome
    ids = rec.command_ids()
    assert ids[:2] == [mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] * 2
    assert rec.message_intervals[mavlink.MAVLINK_MSG_ID_ATTITUDE] == 4000.0
    assert rec.message_intervals[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 4000.0
    assert ids.index(mavlink.MAV_CMD_DO_SET_MODE) < ids.index(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert rec.setpoints_before_offboard >= 0.5 * 250 - 1  # 0.5 s of setpoints first
    assert rec.max_altitude_m == pytest.approx(0.8, abs=0.05)
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02
    assert report.rms_position_error_m < 0.01
    assert report.trajectory_ticks == pytest.approx(EIGHT.duration_s * 250, abs=2)
    assert report.overruns == 0
    assert {hb for hb in rec.companion_heartbeats} == {(18, 1, 191)}
    # PX4 is flown as before: OFFBOARD, no ArduPilot parameter checks.
    assert report.extra["autopilot"] == "px4" and rec.param_requests == []
    assert rec.mode_requests() == [(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6.0)]


def test_motor_path_sends_armed_lockstep_frames():
    report, rec = _fly(output="motors")
    assert report.exit_code == EXIT_OK, report.outcome
    assert rec.motor_setpoints > 1000 and rec.attitude_setpoints == 0
    assert rec.lockstep_flags == {mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP}
    # The fake keeps a motor-path vehicle level, so only the climb and the landing count.
    assert 0.6 < rec.max_altitude_m < 1.2
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02


def test_denied_offboard_aborts_without_arming():
    report, rec = _fly(Script(deny_offboard=True))
    assert report.exit_code == EXIT_ABORTED
    assert "DENIED" in report.outcome
    assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in rec.command_ids()
    assert rec.armed_at_s is None
    assert report.failsafes[0].kind == "command refused"


def test_unanswered_arm_is_retried_then_aborts():
    script = Script(ignore_commands=frozenset({mavlink.MAV_CMD_COMPONENT_ARM_DISARM}))
    report, rec = _fly(script, command_timeout_wall_s=0.1, command_retries=2)
    assert report.exit_code == EXIT_ABORTED
    arms = [conf for cmd, _, conf in rec.commands if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arms == [0, 1, 2]
    assert "no acknowledgement" in report.outcome


def test_garbage_on_the_link_does_not_stop_the_flight():
    report, _rec = _fly(Script(garbage_every=50))
    assert report.exit_code == EXIT_OK, report.outcome
    assert report.link["bad_packets"] > 10


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["mass", "inertia", "covariance"])
def test_a_non_finite_number_anywhere_in_an_estimate_is_caught(bad, where):
    inertia = np.diag([0.01, 0.01, 0.02])
    cov = np.eye(7)
    mass = 0.7
    if where == "mass":
        mass = bad
    elif where == "inertia":
        inertia[1, 2] = bad
    else:
        cov[6, 3] = bad
    assert estimate_is_finite(ParameterEstimate(0.7, np.diag([0.01, 0.01, 0.02]), np.eye(7)))
    assert not estimate_is_finite(ParameterEstimate(mass, inertia, cov))


# ----- lock-step determinism: `sitl serve --lockstep` as a subprocess -----------------------


class LateClock:
    """The wall clock, :attr:`jump_s` later every :attr:`every` readings: to the flight loop,
    a vehicle whose answers keep coming late (as on a loaded machine), so that setpoints are
    sent again for want of an answer."""

    def __init__(self, jump_s: float = 0.15, every: int = 97) -> None:
        self.jump_s = jump_s
        self.every = every
        self.readings = 0
        self.late_s = 0.0

    def __call__(self) -> float:
        self.readings += 1
        if self.readings % self.every == 0:
            self.late_s += self.jump_s
        return time.monotonic() + self.late_s


def _lockstep_flight(tmp_path, name: str, wall_clock) -> tuple[dict, bytes]:
    """A short attitude-path flight of `sitl serve --lockstep --seed 3` (identifying the whole
    body from its 50 Hz PWM); the JSON result and the per-tick table."""
    log = FlightLog(tmp_path / name, sim_time=True)
    link = Link("udpin:127.0.0.1:0", log=log, clock=wall_clock)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "--lockstep", "--seed", "3",
         "--mavlink", f"udpout:127.0.0.1:{link.local_port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    options = flight_options(
        output="attitude", lockstep=True, param_error=0.3, motor_output_rate=50.0,
        duration=3.0, size=1.0, period=3.0, altitude=0.8,
    )  # fmt: skip
    try:
        code, result = fly(options, link=link, wall_clock=wall_clock)
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    assert code == EXIT_OK, result["outcome"]
    return result, log.table_path.read_bytes()


@pytest.mark.slow
def test_a_lockstep_flight_is_the_same_however_late_the_answers_come(tmp_path):
    on_time, table = _lockstep_flight(tmp_path, "on_time", time.monotonic)
    late, late_table = _lockstep_flight(tmp_path, "late", LateClock())
    # the late flight did send setpoints again, and got their steps' telemetry twice (the
    # on-time one may too, on a loaded machine: its wall clock is the real one)
    assert late["link"]["repeats"] > 0
    assert late_table == table
    for key in ("rms_position_error_m", "max_position_error_m", "identified", "ticks"):
        assert late[key] == on_time[key], key
    assert late["overruns"] == on_time["overruns"] == 0

"""The runtime's checks of the vehicle: each check's failsafe step (implausible telemetry, a
vehicle not where the commands take it, a lost link, stale telemetry, the vehicle's own
judgement), then flights against a scripted PX4-like vehicle on loopback UDP: a silent
vehicle or stale telemetry in the air asks the vehicle to land, a silent vehicle on the
ground stops. (Implausible telemetry, a disobeying vehicle and the vehicle's own judgement in
a flight: tests/test_runtime_failsafes.py.)"""

import math
import os
import sys

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    NOMINAL,
    QUICK_EIGHT,
    FakeVehicle,
    Script,
    fast_config,
    fly_runtime,
)

from companion.follow_monitor import FollowMonitor
from companion.link import PX4_PROFILE, VehicleInfo, mavlink
from companion.runtime import EXIT_ABORTED
from companion.runtime.config import FlightConfig
from companion.runtime.obedience import ObedienceWatch
from companion.runtime.phase import Distrust, Phase, Stop, VehicleLand
from companion.runtime.references import at_rest
from companion.runtime.vehicle_checks import VehicleChecks
from companion.state import VehicleState
from companion.telemetry_gate import TelemetryGate

CONFIG = FlightConfig()
NOW_S = 100.0


def _checks() -> VehicleChecks:
    obedience = ObedienceWatch(NOMINAL, FollowMonitor(), motors=False)
    return VehicleChecks(CONFIG, TelemetryGate(CONFIG.gate), obedience)


def _state(t_s=1.0, pos=(0.0, 0.0, 1.0), euler=(0.0, 0.0, 0.0)) -> VehicleState:
    zero = np.zeros(3)
    return VehicleState(t_s, np.array(pos), zero, np.array(euler), zero)


def _vehicle(heartbeat_s=NOW_S, armed=False) -> VehicleInfo:
    vehicle = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    vehicle.last_heartbeat_s = heartbeat_s
    vehicle.heartbeats = 1
    if armed:
        vehicle.base_mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return vehicle


def _link_step(checks, vehicle, last_state_wall_s=NOW_S, phase=Phase.TRAJECTORY):
    airborne = phase is Phase.TRAJECTORY
    return checks.link_step(
        vehicle, NOW_S, last_state_wall_s, phase, airborne, PX4_PROFILE, touched_down=False
    )


def test_implausible_telemetry_is_distrusted_at_the_first_state_the_gate_fails():
    checks = _checks()
    good, bad = _state(), _state(t_s=1.004, pos=(0.0, 0.0, math.nan))
    assert checks.implausible([good], NOW_S) is None
    step = checks.implausible([_state(t_s=1.002), bad, _state(t_s=1.006)], NOW_S)
    assert step == Distrust("implausible telemetry", "a number is not finite")
    assert (checks.gate.passed, checks.gate.failed) == (2, 1)  # none checked after the bad one


def test_a_vehicle_tilted_or_away_from_the_reference_is_distrusted():
    checks = _checks()
    level = _state()
    assert checks.disobeying(level, at_rest(level)) is None
    tilted = _state(euler=(math.radians(80.0), 0.0, 0.0))
    step = checks.disobeying(tilted, at_rest(level))
    assert type(step) is Distrust and step.kind == "not following commands"
    assert step.detail.startswith("tilt 80 deg")
    away = _state(pos=(CONFIG.max_tracking_error_m + 0.1, 0.0, 1.0))
    step = checks.disobeying(away, at_rest(level))
    assert type(step) is Distrust and "from the reference" in step.detail


def test_nothing_is_judged_before_the_vehicle_is_heard():
    assert _link_step(_checks(), None, last_state_wall_s=-math.inf) is None


def test_a_lost_link_comes_before_stale_telemetry():
    lost = _vehicle(heartbeat_s=NOW_S - CONFIG.link_timeout_wall_s - 1.0)
    step = _link_step(_checks(), lost, last_state_wall_s=-math.inf)
    assert type(step) is VehicleLand and step.kind == "lost link"
    step = _link_step(_checks(), lost, phase=Phase.PRESTREAM)
    assert type(step) is Stop and step.outcome == "aborted: lost link"


def test_stale_telemetry_asks_the_vehicle_to_land_in_the_air():
    stale_s = NOW_S - CONFIG.stale_timeout_wall_s - 0.1
    step = _link_step(_checks(), _vehicle(), last_state_wall_s=stale_s)
    assert step == VehicleLand(
        "stale telemetry", f"no fresh state for {CONFIG.stale_timeout_wall_s:g} s"
    )


def test_a_vehicle_that_disarms_in_flight_is_distrusted():
    checks = _checks()
    assert _link_step(checks, _vehicle(armed=True)) is None
    disarmed = _vehicle(armed=False)
    disarmed.heartbeats = 2
    step = _link_step(checks, disarmed)
    assert step == Distrust("disarmed", "the vehicle reports disarmed while flying")


def _fly(script, **cfg):
    config = fast_config(**cfg)
    with FakeVehicle(script) as fake:
        return fly_runtime(fake, NOMINAL, QUICK_EIGHT, config)


def test_telemetry_loss_in_flight_asks_the_vehicle_to_land():
    report, rec = _fly(Script(telemetry_stops_at_s=3.0), stale_timeout_wall_s=0.3)
    assert report.exit_code == EXIT_ABORTED
    assert [e.kind for e in report.failsafes] == ["stale telemetry"]
    assert rec.command_ids()[-1] == mavlink.MAV_CMD_NAV_LAND
    assert any("stale telemetry" in t for t in rec.statustexts)


def test_lost_link_in_flight_asks_the_vehicle_to_land():
    report, rec = _fly(Script(heartbeats_stop_at_s=3.0), link_timeout_wall_s=0.5)
    assert report.exit_code == EXIT_ABORTED
    assert report.failsafes[0].kind == "lost link"
    assert mavlink.MAV_CMD_NAV_LAND in rec.command_ids()


def test_lost_link_before_take_off_stops_without_arming():
    # a long pre-stream keeps the flight on the ground until the link times out
    script = Script(heartbeats_stop_at_s=0.1)
    report, rec = _fly(script, link_timeout_wall_s=0.5, prestream_s=30.0)
    assert report.exit_code == EXIT_ABORTED
    assert report.outcome == "aborted: lost link"
    assert [e.kind for e in report.failsafes] == ["lost link"]
    assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in rec.command_ids()

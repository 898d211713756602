"""The runtime's checks of the vehicle against a scripted PX4-like vehicle on loopback UDP:
a silent vehicle or stale telemetry in the air asks the vehicle to land, a silent vehicle on
the ground stops. (Implausible telemetry, a disobeying vehicle and the vehicle's own
judgement: tests/test_runtime_failsafes.py.)"""

import os
import sys

os.environ.setdefault("MAVLINK20", "1")

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import FakeVehicle, Script, fly_runtime

from companion.link import mavlink
from companion.runtime import EXIT_ABORTED, FlightConfig
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
EIGHT = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8, ramp_s=0.5)
FAST = {"takeoff_min_s": 1.5, "settle_s": 0.3, "descent_speed_m_s": 1.0, "brake_s": 0.5}


def _fly(script, **cfg):
    config = FlightConfig(**{**FAST, "output": "attitude", "lockstep": True, **cfg})
    with FakeVehicle(script) as fake:
        return fly_runtime(fake, NOMINAL, EIGHT, config)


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

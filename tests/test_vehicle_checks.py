"""The runtime's checks of the vehicle against a scripted PX4-like vehicle on loopback UDP:
a silent vehicle or stale telemetry in the air asks the vehicle to land, a silent vehicle on
the ground stops. (Implausible telemetry, a disobeying vehicle and the vehicle's own
judgement: tests/test_runtime_failsafes.py.)"""

import os
import sys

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

from companion.link import mavlink
from companion.runtime import EXIT_ABORTED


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

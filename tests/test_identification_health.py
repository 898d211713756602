"""The identifier in flight, seen from the runtime: its report reaching a ground station on
loopback UDP on the stream's schedule, the identification failsafe's step for each failure,
and flights against a scripted PX4-like vehicle on loopback UDP (a failing identifier hands
over to the nominal controller, which holds then lands; a failing take-off law asks the
vehicle to land). (The estimate reaching the ground station during a real flight:
tests/test_gcs_stream.py.)"""

import math
import os
import sys

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    NOMINAL,
    QUICK_EIGHT,
    FakeVehicle,
    PointMassController,
    fast_config,
    fly_runtime,
)

from companion.control import ParameterEstimate
from companion.controllers import make_controller
from companion.gcs_stream import NAMES, STREAM_PERIOD_S
from companion.link import Link, mavlink
from companion.runtime import EXIT_ABORTED, EXIT_FAILSAFE
from companion.runtime.identification_health import (
    IdentificationReporter,
    identification_failsafe,
)
from companion.runtime.laws import FlightLaws
from companion.runtime.motor_feed import MotorOutputFeed
from companion.runtime.phase import NominalHold, Phase, VehicleLand
from companion.runtime.references import at_rest
from companion.state import VehicleState


def _ground_station():
    """A ground station listening on loopback, and a link sending to it."""
    station = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    link = Link(f"udpout:127.0.0.1:{station.port.getsockname()[1]}")
    return station, link


def _received(station, kind):
    out = []
    while (msg := station.recv_match(type=kind, blocking=True, timeout=0.3)) is not None:
        out.append(msg)
    return out


def test_the_identification_reaches_the_ground_station_when_the_stream_is_due():
    station, link = _ground_station()
    said = []
    reporter = IdentificationReporter(link, said.append)
    flight_law = make_controller("inverse-dynamics", NOMINAL, True)
    try:
        reporter.report(2.0, flight_law)
        reporter.report(2.0 + 0.5 * STREAM_PERIOD_S, flight_law)  # not due yet
        values = _received(station, "NAMED_VALUE_FLOAT")
        reporter.report(2.0 + STREAM_PERIOD_S, flight_law)
        later = _received(station, "NAMED_VALUE_FLOAT")
    finally:
        station.close()
        link.close()
    assert [v.name for v in values] == list(NAMES)
    assert {v.time_boot_ms for v in values} == {2000}
    assert dict((v.name, v.value) for v in values)["id_mass"] == pytest.approx(NOMINAL.mass_kg)
    assert len(later) == len(NAMES) and later[0].time_boot_ms == 2200
    assert said == []  # nothing converged, rejected or frozen yet


def test_a_law_without_an_identifier_reports_nothing():
    station, link = _ground_station()
    try:
        IdentificationReporter(link, print).report(2.0, PointMassController(NOMINAL, True))
        assert _received(station, "NAMED_VALUE_FLOAT") == []
    finally:
        station.close()
        link.close()


def _laws(flying_flight_law=True):
    def factory(vehicle, adaptive):
        return PointMassController(vehicle, adaptive)

    config = fast_config()
    laws = FlightLaws(NOMINAL, factory, True, MotorOutputFeed(NOMINAL, config, None, print))
    laws.start_takeoff()
    if flying_flight_law:
        laws.start_flight_law()
    laws.error = "ZeroDivisionError: law blew up"
    return laws


def _step(mass_kg, healthy=True):
    """A law's output at rest at 1 m, with an estimate of ``mass_kg``."""
    zero = np.zeros(3)
    state = VehicleState(1.0, np.array([0.0, 0.0, 1.0]), zero, zero, zero)
    out = PointMassController(NOMINAL, True).update(state, at_rest(state))
    return out, ParameterEstimate(mass_kg, NOMINAL.inertia_kg_m2, healthy=healthy)


def test_a_failing_flight_law_falls_back_to_the_nominal_hold_saying_why():
    laws = _laws()
    assert identification_failsafe(Phase.TRAJECTORY, laws, None) == NominalHold(
        "controller failure", "ZeroDivisionError: law blew up"
    )
    step = identification_failsafe(Phase.TRAJECTORY, laws, _step(mass_kg=math.nan))
    assert step == NominalHold("NaN estimate", "the identifier's estimate is not finite")
    assert step.identified is None  # a NaN estimate is never kept


def test_an_identifier_that_froze_itself_keeps_its_last_estimate_for_the_landing():
    out_est = _step(mass_kg=0.9, healthy=False)
    step = identification_failsafe(Phase.TAKEOFF, _laws(), out_est)
    assert type(step) is NominalHold and step.kind == "identifier unhealthy"
    assert step.identified is out_est[1]


def test_a_failing_law_that_is_not_the_flight_law_asks_the_vehicle_to_land():
    step = identification_failsafe(Phase.TAKEOFF, _laws(flying_flight_law=False), None)
    assert step == VehicleLand(
        "controller failure", "takeoff controller: ZeroDivisionError: law blew up"
    )


@pytest.mark.parametrize(
    ("fail", "kind"),
    [
        ("unhealthy", "identifier unhealthy"),
        ("nan", "NaN estimate"),
        ("raise", "controller failure"),
    ],
)
def test_diverging_identifier_holds_on_nominal_then_lands(fail, kind):
    built = []

    def factory(vehicle, adaptive):
        c = PointMassController(vehicle, adaptive, fail_after=100, fail=fail)
        built.append(c)
        return c

    with FakeVehicle() as fake:
        report, rec = fly_runtime(fake, NOMINAL, QUICK_EIGHT, fast_config(), factory)
    assert report.exit_code == EXIT_FAILSAFE, report.outcome
    assert [e.kind for e in report.failsafes] == [kind]
    assert "nominal" in report.failsafes[0].action
    assert report.extra["identifier_healthy"] is False
    # take-off, the adaptive one, then the nominal one that held and landed
    assert [c.adaptive for c in built] == [False, True, False]
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02


class _TakeOffLawThatFails(PointMassController):
    """The take-off (nominal) law raising after some updates: nothing to fall back to."""

    def __init__(self, vehicle, adaptive):
        super().__init__(vehicle, adaptive)
        self.fail, self.fail_after = "raise", None if adaptive else 100


def test_a_failing_take_off_law_asks_the_vehicle_to_land():
    with FakeVehicle() as fake:
        report, rec = fly_runtime(fake, NOMINAL, QUICK_EIGHT, fast_config(), _TakeOffLawThatFails)
    assert report.exit_code == EXIT_ABORTED, report.outcome
    assert [e.kind for e in report.failsafes] == ["controller failure"]
    assert report.failsafes[0].detail.startswith("takeoff controller")
    assert rec.command_ids()[-1] == mavlink.MAV_CMD_NAV_LAND

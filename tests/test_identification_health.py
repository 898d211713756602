"""The identification failsafe against a scripted PX4-like vehicle on loopback UDP: a failing
identifier hands over to the nominal controller, which holds then lands; a failing take-off
law asks the vehicle to land. (The estimate reaching the ground station during a real flight:
tests/test_gcs_stream.py.)"""

import os
import sys

os.environ.setdefault("MAVLINK20", "1")

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    NOMINAL,
    QUICK_EIGHT,
    FakeVehicle,
    PointMassController,
    fast_config,
    fly_runtime,
)

from companion.link import mavlink
from companion.runtime import EXIT_ABORTED, EXIT_FAILSAFE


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

"""companion.runtime.failsafes: what a silent vehicle, stale telemetry and the vehicle's own
judgement mean in each phase (pure: wall times in, the step out)."""

import pytest

from companion.link import ARDUPILOT_PROFILE, PX4_PROFILE, VehicleInfo, mavlink
from companion.runtime.config import EXIT_ABORTED, FlightConfig
from companion.runtime.failsafes import judged, lost_link, stale_telemetry
from companion.runtime.obedience import Judgement, Verdict
from companion.runtime.phase import Distrust, Phase, Stop, VehicleDisarmed, VehicleLand

CONFIG = FlightConfig()


def _vehicle(last_heartbeat_s: float) -> VehicleInfo:
    vehicle = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    vehicle.last_heartbeat_s = last_heartbeat_s
    return vehicle


def test_a_lost_link_asks_the_vehicle_to_land_in_the_air_and_stops_on_the_ground():
    timeout = CONFIG.link_timeout_wall_s
    assert lost_link(10.0, _vehicle(10.0 - timeout), CONFIG, airborne=True) is None
    late = _vehicle(10.0 - timeout - 0.01)
    assert lost_link(10.0, late, CONFIG, airborne=True) == VehicleLand(
        "lost link", f"no heartbeat for {timeout:g} s"
    )
    step = lost_link(10.0, late, CONFIG, airborne=False)
    assert type(step) is Stop and step.code == EXIT_ABORTED and step.outcome.endswith("link")


@pytest.mark.parametrize("phase", [Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARMING])
def test_stale_telemetry_stops_a_flight_that_needs_it_on_the_ground(phase):
    stale = 10.0 - CONFIG.stale_timeout_wall_s - 0.01
    step = stale_telemetry(10.0, stale, CONFIG, False, phase)
    assert type(step) is Stop and step.outcome == "aborted: no telemetry"
    assert type(stale_telemetry(10.0, stale, CONFIG, True, Phase.TRAJECTORY)) is VehicleLand
    assert stale_telemetry(10.0, 9.99, CONFIG, True, Phase.TRAJECTORY) is None


@pytest.mark.parametrize("phase", [Phase.CONFIGURE, Phase.PREFLIGHT, Phase.DISARMING])
def test_stale_telemetry_is_no_failsafe_where_none_is_expected(phase):
    assert stale_telemetry(100.0, 0.0, CONFIG, False, phase) is None


def test_the_vehicles_judgement_becomes_distrust_the_end_or_a_stop_naming_its_mode():
    assert judged(Judgement(Verdict.DISTRUST, "disobeys", "tilted"), PX4_PROFILE) == Distrust(
        "disobeys", "tilted"
    )
    assert judged(Judgement(Verdict.LANDED, "", "disarmed"), PX4_PROFILE) == VehicleDisarmed(
        "disarmed"
    )
    left = judged(Judgement(Verdict.LEFT_MODE, "mode change", "hold"), ARDUPILOT_PROFILE)
    assert type(left) is Stop and left.outcome == "vehicle left guided"
    assert left.action == "stop (vehicle in charge)"

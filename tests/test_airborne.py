"""companion.runtime.airborne: the airborne phases' references and the step each phase's
handler returns at a tick (real controllers on the nominal vehicle, the figure-eight)."""

import numpy as np
import pytest

from companion.controllers import make_controller
from companion.link import VehicleInfo, mavlink
from companion.runtime import FlightConfig, FlightLaws
from companion.runtime.airborne import LANDED_CONFIRM_S, AirbornePhases
from companion.runtime.motor_feed import MotorOutputFeed
from companion.runtime.phase import Go, Land, Phase, VehicleLand
from companion.runtime.references import ReferenceFollower
from companion.state import VehicleState
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
CONFIG = FlightConfig()


def _phases() -> AirbornePhases:
    feed = MotorOutputFeed(NOMINAL, CONFIG, None, lambda text: None)
    laws = FlightLaws(
        NOMINAL, lambda v, adaptive: make_controller("inverse-dynamics", v, adaptive), True, feed
    )
    laws.prebuild()
    return AirbornePhases(CONFIG, FigureEight(), ReferenceFollower(4), laws)


def _state(t_s: float, z_m: float = 0.0, vz_m_s: float = 0.0) -> VehicleState:
    return VehicleState(
        t_s=t_s,
        pos_nwu_m=np.array([0.0, 0.0, z_m]),
        vel_nwu_m_s=np.array([0.0, 0.0, vz_m_s]),
        euler_rad=np.zeros(3),
        rate_flu_rad_s=np.zeros(3),
    )


def test_take_off_climbs_then_hands_over_to_the_trajectory_at_its_end():
    phases = _phases()
    takeoff = phases.take_off(_state(1.0))
    end_s = 1.0 + takeoff.duration_s
    assert phases.references.end_s == pytest.approx(end_s)
    assert phases.before_control(Phase.TAKEOFF, _state(1.5, 0.2)) is None
    assert phases.before_control(Phase.TAKEOFF, _state(end_s, 1.5)) == Go(Phase.TRAJECTORY)


def test_the_trajectory_lands_on_the_landing_law_and_a_hold_on_the_law_that_held():
    phases = _phases()
    phases.take_off(_state(0.0))
    phases.fly_trajectory(10.0)
    end_s = phases.references.end_s
    assert phases.before_control(Phase.TRAJECTORY, _state(end_s - 0.004, 1.5)) is None
    assert phases.laws.identified is None
    assert phases.before_control(Phase.TRAJECTORY, _state(end_s, 1.5)) == Land()
    assert phases.laws.identified is not None  # the belief the landing flies on
    phases.hold(end_s, _state(end_s, 1.5))
    hold_end_s = phases.references.end_s
    assert hold_end_s == pytest.approx(end_s + CONFIG.brake_s + CONFIG.hold_s)
    step = phases.before_control(Phase.HOLD, _state(hold_end_s, 1.5))
    assert step == Land(phases.laws.current)


def test_a_landing_is_touched_down_after_staying_low_and_slow_and_times_out_without():
    phases = _phases()
    phases.take_off(_state(0.0, 0.1))
    assert phases.land(5.0, _state(5.0, 1.5), None)
    end_s = phases.references.end_s
    in_air = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert phases.landing_step(_state(end_s, 0.1, -0.5), in_air) is None  # still descending
    assert phases.landed_since is None
    assert phases.landing_step(_state(end_s, 0.12), in_air) is None
    assert phases.landed_since == end_s
    touched = phases.landing_step(_state(end_s + LANDED_CONFIRM_S, 0.12), in_air)
    assert touched == Go(Phase.DISARMING)
    # a landing that never reaches the ground ends in the vehicle's own
    phases.land(20.0, _state(20.0, 1.5), None)
    late_s = phases.references.end_s + CONFIG.land_timeout_s + 0.004
    step = phases.landing_step(_state(late_s, 1.0), in_air)
    assert type(step) is VehicleLand and step.kind == "landing timeout"


def test_no_landing_is_planned_before_a_take_off():
    assert not _phases().land(1.0, _state(1.0), None)

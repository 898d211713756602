"""Which law flies: the take-off, flight, landing and fallback laws of a flight, their
updates and the estimate taken from them (real controllers on the nominal vehicle)."""

import math

import numpy as np
import pytest

from companion.control import ParameterEstimate
from companion.controllers import make_controller
from companion.runtime import FlightConfig, FlightLaws
from companion.runtime.motor_feed import MotorOutputFeed
from companion.state import VehicleState
from companion.trajectory import Hover
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


def _laws(built: list | None = None) -> FlightLaws:
    def factory(vehicle, adaptive):
        if built is not None:
            built.append((vehicle.mass_kg, adaptive))
        return make_controller("inverse-dynamics", vehicle, adaptive)

    feed = MotorOutputFeed(NOMINAL, FlightConfig(), None, lambda text: None)
    return FlightLaws(NOMINAL, factory, True, feed)


def _hover_state() -> VehicleState:
    return VehicleState(
        t_s=0.0,
        pos_nwu_m=np.array([0.0, 0.0, 1.0]),
        vel_nwu_m_s=np.zeros(3),
        euler_rad=np.zeros(3),
        rate_flu_rad_s=np.zeros(3),
    )


def test_takeoff_and_flight_laws_are_the_prebuilt_ones_then_built_on_demand():
    built = []
    laws = _laws(built)
    laws.prebuild()
    assert built == [(NOMINAL.mass_kg, False), (NOMINAL.mass_kg, True)]
    laws.start_takeoff()
    laws.start_trajectory()
    assert laws.current is laws.flight and laws.flight.identifier is not None
    assert len(built) == 2  # nothing built in the loop
    laws.fall_back_to_nominal()
    assert laws.flight is None and laws.current.identifier is None


def test_the_fallback_keeps_the_estimate_it_is_given_and_the_one_taken_before_otherwise():
    laws = _laws()
    taken = ParameterEstimate(NOMINAL.mass_kg * 1.1, NOMINAL.inertia_kg_m2)
    laws.identified = taken
    laws.start_takeoff()
    laws.start_flight_law()
    laws.fall_back_to_nominal()
    assert laws.identified is taken
    frozen = ParameterEstimate(NOMINAL.mass_kg * 1.2, NOMINAL.inertia_kg_m2, healthy=False)
    laws.fall_back_to_nominal(frozen)
    assert laws.identified is frozen and laws.current.identifier is None


def test_the_landing_law_flies_a_healthy_identified_belief_and_the_nominal_otherwise():
    built = []
    laws = _laws(built)
    heavier = ParameterEstimate(NOMINAL.mass_kg * 1.2, NOMINAL.inertia_kg_m2)
    laws.identified = heavier
    laws.landing_law()
    assert built[-1] == (pytest.approx(NOMINAL.mass_kg * 1.2), False)
    for bad in (
        ParameterEstimate(NOMINAL.mass_kg * 1.2, NOMINAL.inertia_kg_m2, healthy=False),
        ParameterEstimate(math.nan, NOMINAL.inertia_kg_m2),
        ParameterEstimate(-1.0, NOMINAL.inertia_kg_m2),  # not a valid vehicle body
    ):
        laws.identified = bad
        laws.landing_law()
        assert built[-1] == (NOMINAL.mass_kg, False)


class _Raising:
    def update(self, state, ref):
        raise RuntimeError("boom")


def test_a_raising_law_gives_no_step_and_says_why():
    laws = _laws()
    ref = Hover((0.0, 0.0, 1.0)).sample(0.0)
    assert laws.control(_Raising(), _hover_state(), ref) is None
    assert laws.error == "RuntimeError: boom"
    good = make_controller("inverse-dynamics", NOMINAL, False)
    out, est = laws.control(good, _hover_state(), ref)
    assert out.thrust_n > 0.0 and est.mass_kg == NOMINAL.mass_kg

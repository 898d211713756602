"""sitl.simulation: the simulator assembled once (plant, wind, sensors, flight controller)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import frames
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.errors import SimulationError, SitlError
from sitl.simulation import Simulation
from sitl.wind import WindConfig

VEHICLE = load_vehicle(default_truth_path())
GUSTY = WindConfig.preset("moderate", 4.0, 0.5)


def _airborne(seed: int = 5) -> Simulation:
    return Simulation(VEHICLE, wind_config=GUSTY, seed=seed, start_airborne=True)


def test_advancing_in_one_call_equals_advancing_tick_by_tick():
    whole, stepped = _airborne(), _airborne()
    whole.advance(137)
    for _ in range(137):
        stepped.advance(1)
    assert whole.tick == stepped.tick == 137
    assert np.array_equal(whole.plant.state.pos_nwu_m, stepped.plant.state.pos_nwu_m)
    assert whole.motor_command == stepped.motor_command
    assert whole.measurement().flat == stepped.measurement().flat


def test_a_seed_reproduces_the_wind_and_the_sensors_and_another_seed_does_not():
    a, b, c = _airborne(5), _airborne(5), _airborne(6)
    for sim in (a, b, c):
        sim.advance(500)
    assert a.measurement().flat == b.measurement().flat
    assert a.measurement().flat != c.measurement().flat


def test_the_flight_controller_runs_every_fc_period_on_the_tick_clock():
    sim = Simulation(VEHICLE, physics_rate_hz=1000.0, fc_rate_hz=250.0, start_airborne=True)
    assert sim.fc_every == 4
    sim.advance(10)
    assert sim.t_us == 10_000 and sim.t_s == pytest.approx(0.01)
    # cycles at ticks 0, 4 and 8: the command the plant holds was written at tick 8
    assert sim.motor_command_t_us == 8_000
    assert sim.ticks_for(0.0001) == 1 and sim.ticks_for(0.25) == 250


def test_an_airborne_start_hovers_armed_in_hold_where_asked():
    sim = Simulation(
        VEHICLE, start_airborne=True, start_pos_nwu_m=(1.0, -2.0, 3.0), start_yaw_rad=0.5
    )
    state = sim.plant.state
    assert state.pos_nwu_m.tolist() == [1.0, -2.0, 3.0]
    assert float(frames.euler_from_quat(state.quat_nwu_flu)[2]) == pytest.approx(0.5)
    assert sim.fc.armed and sim.fc.mode == fcm.HOLD
    sim.advance(sim.ticks_for(1.0))
    assert np.linalg.norm(sim.plant.state.pos_nwu_m - [1.0, -2.0, 3.0]) < 0.1


def test_a_ground_start_rests_disarmed_and_an_airborne_default_is_above_the_origin():
    ground = Simulation(VEHICLE, start_pos_nwu_m=(4.0, 0.0, 0.0))
    assert not ground.fc.armed and ground.plant.state.pos_nwu_m.tolist() == [4.0, 0.0, 0.0]
    up = Simulation(VEHICLE, start_airborne=True, start_altitude_m=1.5)
    assert up.plant.state.pos_nwu_m.tolist() == [0.0, 0.0, 1.5]


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"fc_rate_hz": 0.0}, "fc_rate_hz must be finite and > 0"),
        ({"fc_rate_hz": math.inf}, "fc_rate_hz must be finite and > 0"),
        ({"start_airborne": True, "start_altitude_m": -1.0}, "start altitude must be > 0 m"),
    ],
)
def test_an_impossible_simulation_is_a_simulation_error(options, message):
    with pytest.raises(SimulationError, match=message) as info:
        Simulation(VEHICLE, **options)
    assert isinstance(info.value, SitlError)

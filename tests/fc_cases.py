"""The flight controller in the simulation, no sockets: the cases its tests share."""

from __future__ import annotations

from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation

VEHICLE = load_vehicle(default_truth_path())
LEVEL_NED = (1.0, 0.0, 0.0, 0.0)
RATES_IGNORED = (
    fcm.TYPEMASK_ROLL_RATE_IGNORE | fcm.TYPEMASK_PITCH_RATE_IGNORE | fcm.TYPEMASK_YAW_RATE_IGNORE
)
FC_PERIOD_S = 0.004


def fc_sim(airborne: bool = True, noise: bool = True, seed: int = 3) -> Simulation:
    return Simulation(
        VEHICLE,
        sensor_config=SensorConfig() if noise else SensorConfig.ideal(),
        seed=seed,
        start_airborne=airborne,
        start_altitude_m=2.0,
    )


def fly_attitude(sim: Simulation, seconds: float, q_ned, thrust: float, mask=RATES_IGNORED):
    """Stream one attitude setpoint per controller period for ``seconds``."""
    for _ in range(round(seconds / FC_PERIOD_S)):
        sim.fc.attitude_setpoint(sim.t_s, q_ned, (0.0, 0.0, 0.0), thrust, mask)
        sim.advance(sim.fc_every)


def enter_offboard_hovering(sim: Simulation) -> None:
    hover = sim.fc.params["MPC_THR_HOVER"]
    fly_attitude(sim, 0.02, LEVEL_NED, hover)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    assert sim.fc.mode == fcm.OFFBOARD

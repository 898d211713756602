"""sitl.fc.output: which loop drives the motors (motor path, offboard attitude, the level
hold of an expired motor command, the position loop) and the loops' response, against the
real plant and sensors, no sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fc_cases import (
    FC_PERIOD_S,
    LEVEL_NED,
    RATES_IGNORED,
    VEHICLE,
    enter_offboard_hovering,
    fc_sim,
    fly_attitude,
)

from companion import frames
from companion.trajectory import FigureEight
from sitl import fc as fcm
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation


def test_attitude_path_hover_thrust_holds_altitude_and_more_thrust_climbs():
    sim = fc_sim()
    enter_offboard_hovering(sim)
    hover = sim.fc.params["MPC_THR_HOVER"]
    fly_attitude(sim, 2.0, LEVEL_NED, hover)
    assert abs(sim.plant.state.pos_nwu_m[2] - 2.0) < 0.15
    fly_attitude(sim, 1.5, LEVEL_NED, hover * 1.2)
    assert sim.plant.state.pos_nwu_m[2] > 2.8
    assert sim.plant.state.vel_nwu_m_s[2] > 0.8


def test_attitude_loop_tracks_a_roll_and_yaw_step_with_sensor_noise():
    sim = fc_sim(noise=True)
    enter_offboard_hovering(sim)
    roll, yaw = 0.3, 0.5
    # FRD roll/yaw in NED, i.e. the paper's (phi, -theta, -psi)
    q_ned = frames.quat_nwu_flu_to_ned_frd(
        frames.quat_from_euler(frames.euler_ned_frd_to_nwu_flu(np.array([roll, 0.0, yaw])))
    )
    hover = sim.fc.params["MPC_THR_HOVER"]
    fly_attitude(sim, 0.4, q_ned, hover / math.cos(roll))
    euler_ned = frames.euler_nwu_flu_to_ned_frd(
        frames.euler_from_quat(sim.plant.state.quat_nwu_flu)
    )
    assert abs(euler_ned[0] - roll) < 0.03, euler_ned
    fly_attitude(sim, 1.2, q_ned, hover / math.cos(roll))
    euler_ned = frames.euler_nwu_flu_to_ned_frd(
        frames.euler_from_quat(sim.plant.state.quat_nwu_flu)
    )
    assert np.allclose(euler_ned, [roll, 0.0, yaw], atol=0.02), euler_ned
    # positive FRD roll banks right: the vehicle accelerates east (NED +y, NWU -y)
    assert sim.plant.state.vel_nwu_m_s[1] < -0.5


def test_rate_loop_rises_within_60_ms():
    sim = fc_sim(noise=False)
    enter_offboard_hovering(sim)
    hover = sim.fc.params["MPC_THR_HOVER"]
    rate_frd = (1.0, 0.0, 0.0)
    mask = fcm.TYPEMASK_ATTITUDE_IGNORE
    rise_s = None
    for k in range(round(0.2 / FC_PERIOD_S)):
        sim.fc.attitude_setpoint(sim.t_s, LEVEL_NED, rate_frd, hover, mask)
        sim.advance(sim.fc_every)
        if rise_s is None and sim.plant.state.rate_flu_rad_s[0] >= 0.9:
            rise_s = (k + 1) * FC_PERIOD_S
    assert rise_s is not None and rise_s <= 0.06
    assert sim.plant.state.rate_flu_rad_s[0] == pytest.approx(1.0, abs=0.1)


def test_motor_path_applies_commands_only_in_offboard_while_armed():
    sim = fc_sim(airborne=False)
    cmd = [0.7] * 4
    sim.fc.actuator_setpoint(sim.t_s, cmd, True)
    sim.advance(4)
    assert sim.fc.motor_command == [0.0] * 4  # disarmed, POSCTL
    sim.fc.actuator_setpoint(sim.t_s, cmd, True)
    assert sim.fc.command_arm(sim.t_s, True).accepted
    sim.advance(4)
    assert sim.fc.motor_command == [0.0] * 4  # armed but not offboard: idle on the ground
    sim.fc.actuator_setpoint(sim.t_s, cmd, True)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    for _ in range(100):
        sim.fc.actuator_setpoint(sim.t_s, cmd, True)
        sim.advance(4)
    assert sim.fc.motor_command == cmd
    assert sim.plant.state.pos_nwu_m[2] > 0.3
    assert sim.fc.landed_state == fcm.LandedState.IN_AIR
    sim.fc.actuator_setpoint(sim.t_s, cmd, False)  # the frame says its outputs are disarmed
    sim.advance(4)
    assert sim.fc.motor_command == [0.0] * 4


def test_an_attitude_setpoint_replaced_before_a_cycle_flew_it_is_still_the_target():
    sim = fc_sim(noise=False)
    enter_offboard_hovering(sim)
    hover_cmd = sim.fc.allocator.commands_for_thrusts(sim.plant.hover_thrusts_n())
    for _ in range(5):  # the motor path: no attitude loop, no target
        sim.fc.actuator_setpoint(sim.t_s, hover_cmd, True)
        sim.advance(sim.fc_every)
    assert sim.fc.attitude_target is None
    tilted = (math.cos(0.3), math.sin(0.3), 0.0, 0.0)
    taken_s = sim.t_s
    sim.fc.attitude_setpoint(taken_s, tilted, (0.0, 0.0, 0.0), 0.6, RATES_IGNORED)
    sim.fc.actuator_setpoint(taken_s, hover_cmd, True)  # ours replaces it before the cycle
    sim.advance(sim.fc_every)
    assert sim.fc.motor_command == hover_cmd  # the cycle flew the motor command
    # PX4 publishes vehicle_attitude_setpoint on receipt, stamped then, and streams the newest
    target = sim.fc.attitude_target
    assert target is not None and target.stamp_s == taken_s
    assert target.q_ned_frd == pytest.approx(tilted) and target.thrust == 0.6
    # once the attitude loop runs its own target is the newest, of the cycle just run
    fly_attitude(sim, FC_PERIOD_S, LEVEL_NED, sim.fc.params["MPC_THR_HOVER"])
    target = sim.fc.attitude_target
    assert target is not None and target.stamp_s is None
    assert target.q_ned_frd == pytest.approx(LEVEL_NED)


def test_a_motor_setpoint_replaced_before_every_cycle_is_never_flown():
    # a third party's per-motor flood that loses every race to ours: the flight is the one
    # without it, bit for bit (nothing of it reaches the mixer, the plant or the echoes)
    flights = []
    for flooded in (False, True):
        sim = fc_sim(noise=True, seed=5)
        enter_offboard_hovering(sim)
        hover_cmd = sim.fc.allocator.commands_for_thrusts(sim.plant.hover_thrusts_n())
        outputs = []
        for _ in range(100):
            if flooded:
                sim.fc.actuator_setpoint(sim.t_s, [0.7, 0.3, 0.3, 0.7], True)
            sim.fc.actuator_setpoint(sim.t_s, hover_cmd, True)
            sim.advance(sim.fc_every)
            outputs.append(list(sim.fc.motor_command))
        assert sim.fc.attitude_target is None
        flights.append((outputs, sim.plant.state.pos_nwu_m.tolist()))
    assert flights[0] == flights[1]


def _max_tilt_after_motor_commands_stop(expiry_s: float) -> tuple[float, list[str]]:
    """Hover on the motor path, send one roll-heavy command, go silent: the largest tilt over
    the next 1.5 s (the offboard-loss failsafe comes at 1 s) and the events."""
    sim = Simulation(
        VEHICLE,
        sensor_config=SensorConfig.ideal(),
        start_airborne=True,
        fc_params={"COM_MOT_EXP_T": expiry_s},
    )
    hover_cmd = sim.fc.allocator.commands_for_thrusts(sim.plant.hover_thrusts_n())
    for _ in range(3):
        sim.fc.actuator_setpoint(sim.t_s, hover_cmd, True)
        sim.advance(sim.fc_every)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    for _ in range(50):
        sim.fc.actuator_setpoint(sim.t_s, hover_cmd, True)
        sim.advance(sim.fc_every)
    sim.fc.take_events()
    # right motors (PX4 quad-x 0 and 3) up, left ones down: a pure roll torque
    last = [c + d for c, d in zip(hover_cmd, (0.05, -0.05, -0.05, 0.05), strict=True)]
    sim.fc.actuator_setpoint(sim.t_s, last, True)
    tilt = 0.0
    for _ in range(round(1.5 / FC_PERIOD_S)):
        sim.advance(sim.fc_every)
        rot = frames.rotation_from_quat(sim.plant.state.quat_nwu_flu)
        tilt = max(tilt, math.degrees(math.acos(min(max(rot[2, 2], -1.0), 1.0))))
    return tilt, [e.text for e in sim.fc.take_events()]


def test_a_stale_motor_command_expires_and_the_vehicle_is_held_level():
    tilt, texts = _max_tilt_after_motor_commands_stop(fcm.PARAM_SPECS["COM_MOT_EXP_T"].default)
    assert tilt < 10.0
    assert texts[0] == "Motor commands stopped: holding level"
    assert texts[1].startswith("Failsafe: offboard setpoints lost")
    # the same command held open-loop for the whole loss timeout flips the vehicle
    held_tilt, _ = _max_tilt_after_motor_commands_stop(1.0)
    assert held_tilt > 60.0


def test_hold_keeps_position_with_sensor_noise():
    sim = fc_sim(noise=True)
    sim.advance(sim.ticks_for(4.0))
    pos = sim.plant.state.pos_nwu_m
    assert np.linalg.norm(pos - [0.0, 0.0, 2.0]) < 0.1
    assert sim.fc.mode == fcm.HOLD and sim.fc.armed


def test_attitude_path_lets_an_outer_position_loop_track_a_figure_eight():
    """A companion-like outer loop (PD + feed-forward) on SET_ATTITUDE_TARGET semantics."""
    sim = Simulation(VEHICLE, seed=8, start_airborne=True, start_altitude_m=1.5)
    enter_offboard_hovering(sim)
    traj = FigureEight()
    g = VEHICLE.gravity_m_s2
    max_thrust = sim.fc.max_thrust_n
    kp, kd = 6.0, 4.5
    t0 = sim.t_s
    errors = []
    while sim.t_s - t0 < traj.duration_s:
        ref = traj.sample(sim.t_s - t0)
        state = sim.plant.state
        acc = (
            ref.acc_nwu_m_s2
            + kp * (ref.pos_nwu_m - state.pos_nwu_m)
            + kd * (ref.vel_nwu_m_s - state.vel_nwu_m_s)
        )
        force = VEHICLE.mass_kg * (acc + np.array([0.0, 0.0, g]))
        q_nwu = fcm.quat_from_thrust_yaw(force.tolist(), ref.yaw_rad)
        q_ned = frames.quat_nwu_flu_to_ned_frd(np.array(q_nwu))
        yaw_rate_frd = frames.flu_to_frd(np.array([0.0, 0.0, ref.yaw_rate_rad_s]))
        thrust = float(np.linalg.norm(force)) / max_thrust
        sim.fc.attitude_setpoint(sim.t_s, q_ned, yaw_rate_frd, thrust, 3)  # yaw rate as ff
        sim.advance(sim.fc_every)
        errors.append(np.linalg.norm(ref.pos_nwu_m - sim.plant.state.pos_nwu_m))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 0.08, rms
    assert max(errors) < 0.2

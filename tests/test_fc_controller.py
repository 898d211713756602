"""sitl.fc.controller: the flight controller against the real plant and sensors, no sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion import frames
from companion.trajectory import FigureEight
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.fc import FlightController, Result
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation

VEHICLE = load_vehicle(default_truth_path())
LEVEL_NED = (1.0, 0.0, 0.0, 0.0)
RATES_IGNORED = (
    fcm.TYPEMASK_ROLL_RATE_IGNORE | fcm.TYPEMASK_PITCH_RATE_IGNORE | fcm.TYPEMASK_YAW_RATE_IGNORE
)
FC_PERIOD_S = 0.004


def _sim(airborne: bool = True, noise: bool = True, seed: int = 3) -> Simulation:
    return Simulation(
        VEHICLE,
        sensor_config=SensorConfig() if noise else SensorConfig.ideal(),
        seed=seed,
        start_airborne=airborne,
        start_altitude_m=2.0,
    )


def _fly_attitude(sim: Simulation, seconds: float, q_ned, thrust: float, mask=RATES_IGNORED):
    """Stream one attitude setpoint per controller period for ``seconds``."""
    for _ in range(round(seconds / FC_PERIOD_S)):
        sim.fc.attitude_setpoint(sim.t_s, q_ned, (0.0, 0.0, 0.0), thrust, mask)
        sim.advance(sim.fc_every)


def _enter_offboard_hovering(sim: Simulation) -> None:
    hover = sim.fc.params["MPC_THR_HOVER"]
    _fly_attitude(sim, 0.02, LEVEL_NED, hover)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    assert sim.fc.mode == fcm.OFFBOARD


def test_offboard_refused_without_setpoint_stream_and_accepted_with_one():
    sim = _sim(airborne=False)
    reply = sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD)
    assert reply.result == Result.DENIED and "setpoint" in reply.reason
    # one setpoint is not a stream
    sim.fc.actuator_setpoint(sim.t_s, [0.0] * 4, True)
    sim.advance(4)
    assert not sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    sim.fc.actuator_setpoint(sim.t_s, [0.0] * 4, True)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted
    assert sim.fc.mode == fcm.OFFBOARD


def test_offboard_refused_when_the_stream_went_stale():
    sim = _sim(airborne=False)
    for _ in range(3):
        sim.fc.actuator_setpoint(sim.t_s, [0.0] * 4, True)
        sim.advance(4)
    sim.advance(sim.ticks_for(0.6))
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).result == Result.DENIED


def test_attitude_path_hover_thrust_holds_altitude_and_more_thrust_climbs():
    sim = _sim()
    _enter_offboard_hovering(sim)
    hover = sim.fc.params["MPC_THR_HOVER"]
    _fly_attitude(sim, 2.0, LEVEL_NED, hover)
    assert abs(sim.plant.state.pos_nwu_m[2] - 2.0) < 0.15
    _fly_attitude(sim, 1.5, LEVEL_NED, hover * 1.2)
    assert sim.plant.state.pos_nwu_m[2] > 2.8
    assert sim.plant.state.vel_nwu_m_s[2] > 0.8


def test_attitude_loop_tracks_a_roll_and_yaw_step_with_sensor_noise():
    sim = _sim(noise=True)
    _enter_offboard_hovering(sim)
    roll, yaw = 0.3, 0.5
    # FRD roll/yaw in NED, i.e. the paper's (phi, -theta, -psi)
    q_ned = frames.quat_nwu_flu_to_ned_frd(
        frames.quat_from_euler(frames.euler_ned_frd_to_nwu_flu(np.array([roll, 0.0, yaw])))
    )
    hover = sim.fc.params["MPC_THR_HOVER"]
    _fly_attitude(sim, 0.4, q_ned, hover / math.cos(roll))
    euler_ned = frames.euler_nwu_flu_to_ned_frd(
        frames.euler_from_quat(sim.plant.state.quat_nwu_flu)
    )
    assert abs(euler_ned[0] - roll) < 0.03, euler_ned
    _fly_attitude(sim, 1.2, q_ned, hover / math.cos(roll))
    euler_ned = frames.euler_nwu_flu_to_ned_frd(
        frames.euler_from_quat(sim.plant.state.quat_nwu_flu)
    )
    assert np.allclose(euler_ned, [roll, 0.0, yaw], atol=0.02), euler_ned
    # positive FRD roll banks right: the vehicle accelerates east (NED +y, NWU -y)
    assert sim.plant.state.vel_nwu_m_s[1] < -0.5


def test_rate_loop_rises_within_60_ms():
    sim = _sim(noise=False)
    _enter_offboard_hovering(sim)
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
    sim = _sim(airborne=False)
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


@pytest.mark.parametrize(
    ("q", "rates", "thrust", "mask"),
    [
        ((math.nan, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, RATES_IGNORED),
        ((2.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, RATES_IGNORED),
        (LEVEL_NED, (0.0, 0.0, 0.0), 1.5, RATES_IGNORED),
        (LEVEL_NED, (0.0, 0.0, 0.0), -0.2, RATES_IGNORED),
        (LEVEL_NED, (0.0, 0.0, 0.0), math.inf, RATES_IGNORED),
        (LEVEL_NED, (math.nan, 0.0, 0.0), 0.5, 0),
        (LEVEL_NED, (0.0, 100.0, 0.0), 0.5, 0),
        # every field masked (199 = rates, thrust and attitude ignored): nothing to fly
        (LEVEL_NED, (0.0, 0.0, 0.0), 0.5, 199),
        # a yaw rate alone: PX4 publishes no rate setpoint without roll and pitch rates
        (LEVEL_NED, (0.0, 0.0, 0.3), 0.5, fcm.TYPEMASK_ATTITUDE_IGNORE | 3),
    ],
)
def test_bad_attitude_setpoints_are_rejected_and_never_applied(q, rates, thrust, mask):
    sim = _sim()
    _enter_offboard_hovering(sim)
    before = (sim.fc._sp_q, sim.fc._sp_thrust, sim.fc._sp_times)
    reply = sim.fc.attitude_setpoint(sim.t_s, q, rates, thrust, mask)
    assert reply.result == Result.DENIED and reply.reason.startswith("Setpoint rejected")
    assert (sim.fc._sp_q, sim.fc._sp_thrust, sim.fc._sp_times) == before
    sim.advance(sim.ticks_for(0.5))
    assert abs(sim.plant.state.pos_nwu_m[2] - 2.0) < 0.2


def test_a_fully_masked_setpoint_stream_does_not_allow_offboard():
    sim = _sim(airborne=False)
    for _ in range(10):
        reply = sim.fc.attitude_setpoint(sim.t_s, LEVEL_NED, (0.0, 0.0, 0.0), 0.5, 199)
        assert reply.result == Result.DENIED
        sim.advance(sim.fc_every)
    assert not sim.fc.offboard_stream_ok(sim.t_s)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).result == Result.DENIED
    # roll and pitch rates (yaw rate and attitude ignored) are a usable rate setpoint
    rates_only = fcm.TYPEMASK_ATTITUDE_IGNORE | fcm.TYPEMASK_YAW_RATE_IGNORE
    for _ in range(2):
        assert sim.fc.attitude_setpoint(
            sim.t_s, LEVEL_NED, (0.0, 0.0, 0.0), 0.5, rates_only
        ).accepted
        sim.advance(sim.fc_every)
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).accepted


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


def test_failsafe_timeouts_can_be_tightened_but_not_loosened_while_armed():
    sim = _sim()
    fc = sim.fc
    for name in sorted(fcm.FAILSAFE_PARAMS):
        before = fc.params[name]
        reply = fc.set_param(name, fcm.PARAM_SPECS[name].hi)
        assert reply.result == Result.DENIED and "cannot be raised while armed" in reply.reason
        assert fc.params[name] == before
        lower = max(before / 2.0, fcm.PARAM_SPECS[name].lo)
        assert fc.set_param(name, lower).accepted
    assert fc.set_param("MIS_TAKEOFF_ALT", 10.0).accepted  # not a failsafe: free
    assert fc.command_arm(sim.t_s, False, force=True).accepted
    assert fc.set_param("COM_OF_LOSS_T", 60.0).accepted


@pytest.mark.parametrize("bad", [math.nan, -math.inf, 1.01, -0.05])
def test_bad_motor_setpoints_are_rejected(bad):
    fc = FlightController(VEHICLE)
    fc.actuator_setpoint(0.0, [0.2] * 4, True)
    reply = fc.actuator_setpoint(0.1, [0.5, bad, 0.5, 0.5], True)
    assert reply.result == Result.DENIED
    assert fc._sp_motors == [0.2] * 4
    # a rounding error just outside 0..1 is clipped, not rejected
    assert fc.actuator_setpoint(0.2, [1.0 + 1e-6, -1e-6, 0.5, 0.5], True).accepted
    assert fc._sp_motors == [1.0, 0.0, 0.5, 0.5]


def test_setpoint_loss_holds_then_lands_then_disarms():
    sim = _sim()
    sim.fc.set_param("COM_FAIL_ACT_T", 2.0)
    _enter_offboard_hovering(sim)
    hover = sim.fc.params["MPC_THR_HOVER"]
    _fly_attitude(sim, 0.5, LEVEL_NED, hover)
    sim.fc.take_events()
    quiet_from = sim.t_s
    modes = []
    while sim.t_s < quiet_from + 12.0 and sim.fc.armed:
        sim.advance(sim.fc_every)
        if not modes or modes[-1][1] != sim.fc.mode:
            modes.append((sim.t_s - quiet_from, sim.fc.mode))
    texts = [e.text for e in sim.fc.take_events()]
    assert [m for _, m in modes] == [fcm.OFFBOARD, fcm.HOLD, fcm.LAND]
    assert modes[1][0] == pytest.approx(1.0, abs=2 * FC_PERIOD_S)
    assert modes[2][0] == pytest.approx(3.0, abs=2 * FC_PERIOD_S)
    assert texts[0].startswith("Failsafe: offboard setpoints lost")
    assert texts[1] == "Failsafe: landing"
    assert "Landing detected" in texts and texts[-1] == "Disarmed by landing"
    assert not sim.fc.armed
    assert sim.plant.state.on_ground
    assert sim.plant.last_touchdown_speed_m_s < 1.0


def test_hold_keeps_position_with_sensor_noise():
    sim = _sim(noise=True)
    sim.advance(sim.ticks_for(4.0))
    pos = sim.plant.state.pos_nwu_m
    assert np.linalg.norm(pos - [0.0, 0.0, 2.0]) < 0.1
    assert sim.fc.mode == fcm.HOLD and sim.fc.armed


def test_takeoff_climbs_to_takeoff_altitude_then_holds():
    sim = _sim(airborne=False)
    sim.fc.set_param("MIS_TAKEOFF_ALT", 1.5)
    assert sim.fc.command_set_mode(sim.t_s, fcm.TAKEOFF).result == Result.DENIED  # disarmed
    assert sim.fc.command_arm(sim.t_s, True).accepted
    assert sim.fc.command_set_mode(sim.t_s, fcm.TAKEOFF).accepted
    sim.advance(sim.ticks_for(4.0))
    assert sim.fc.mode == fcm.HOLD
    assert sim.plant.state.pos_nwu_m[2] == pytest.approx(1.5, abs=0.2)


def test_disarm_in_the_air_needs_the_force_code():
    sim = _sim()
    sim.advance(8)
    reply = sim.fc.command_arm(sim.t_s, False)
    assert reply.result == Result.DENIED and "not landed" in reply.reason
    assert sim.fc.armed
    assert sim.fc.command_arm(sim.t_s, False, force=True).accepted
    assert not sim.fc.armed


def test_preflight_auto_disarm_after_arming_without_takeoff():
    sim = _sim(airborne=False)
    sim.fc.set_param("COM_DISARM_PRFLT", 1.0)
    sim.fc.command_arm(sim.t_s, True)
    sim.advance(sim.ticks_for(0.9))
    assert sim.fc.armed
    sim.advance(sim.ticks_for(0.2))
    assert not sim.fc.armed


def test_parameters_are_range_checked():
    fc = FlightController(VEHICLE)
    hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / fc.max_thrust_n
    assert fc.params["MPC_THR_HOVER"] == pytest.approx(hover)
    assert fc.set_param("COM_OF_LOSS_T", 0.5).accepted
    assert fc.params["COM_OF_LOSS_T"] == 0.5
    assert fc.set_param("COM_OF_LOSS_T", math.nan).result == Result.DENIED
    assert fc.set_param("COM_OF_LOSS_T", 1e6).result == Result.DENIED
    assert fc.set_param("NO_SUCH", 1.0).result == Result.DENIED
    assert fc.params["COM_OF_LOSS_T"] == 0.5
    with pytest.raises(fcm.FlightControllerError):
        FlightController(VEHICLE, {"MPC_LAND_SPEED": -1.0})


def test_attitude_path_lets_an_outer_position_loop_track_a_figure_eight():
    """A companion-like outer loop (PD + feed-forward) on SET_ATTITUDE_TARGET semantics."""
    sim = Simulation(VEHICLE, seed=8, start_airborne=True, start_altitude_m=1.5)
    _enter_offboard_hovering(sim)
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


def test_no_offboard_loss_is_raised_once_disarmed_on_the_ground():
    sim = _sim(airborne=False, noise=False)
    _enter_offboard_hovering(sim)
    assert sim.fc.command_arm(sim.t_s, True).accepted
    _fly_attitude(sim, 0.2, LEVEL_NED, 0.0)
    assert sim.fc.command_arm(sim.t_s, False).accepted
    sim.fc.take_events()
    quiet_from = sim.t_s
    while sim.t_s < quiet_from + 3.0 * sim.fc.params["COM_OF_LOSS_T"]:
        sim.advance(sim.fc_every)
    texts = [e.text for e in sim.fc.take_events()]
    assert not any("setpoints lost" in t for t in texts), texts
    assert sim.fc.mode == fcm.OFFBOARD and not sim.fc.armed

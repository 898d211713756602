"""sitl.fc.controller: the mode machine (offboard handshake, arming, failsafes, parameters)
against the real plant and sensors, no sockets."""

from __future__ import annotations

import math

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

from sitl import fc as fcm
from sitl.fc import FlightController, Result


def test_offboard_refused_without_setpoint_stream_and_accepted_with_one():
    sim = fc_sim(airborne=False)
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
    sim = fc_sim(airborne=False)
    for _ in range(3):
        sim.fc.actuator_setpoint(sim.t_s, [0.0] * 4, True)
        sim.advance(4)
    sim.advance(sim.ticks_for(0.6))
    assert sim.fc.command_set_mode(sim.t_s, fcm.OFFBOARD).result == Result.DENIED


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
    sim = fc_sim()
    enter_offboard_hovering(sim)
    before = (sim.fc._sp_q, sim.fc._sp_thrust, sim.fc._sp_times)
    reply = sim.fc.attitude_setpoint(sim.t_s, q, rates, thrust, mask)
    assert reply.result == Result.DENIED and reply.reason.startswith("Setpoint rejected")
    assert (sim.fc._sp_q, sim.fc._sp_thrust, sim.fc._sp_times) == before
    sim.advance(sim.ticks_for(0.5))
    assert abs(sim.plant.state.pos_nwu_m[2] - 2.0) < 0.2


def test_a_fully_masked_setpoint_stream_does_not_allow_offboard():
    sim = fc_sim(airborne=False)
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


def test_failsafe_timeouts_can_be_tightened_but_not_loosened_while_armed():
    sim = fc_sim()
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
    sim = fc_sim()
    sim.fc.set_param("COM_FAIL_ACT_T", 2.0)
    enter_offboard_hovering(sim)
    hover = sim.fc.params["MPC_THR_HOVER"]
    fly_attitude(sim, 0.5, LEVEL_NED, hover)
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


def test_takeoff_climbs_to_takeoff_altitude_then_holds():
    sim = fc_sim(airborne=False)
    sim.fc.set_param("MIS_TAKEOFF_ALT", 1.5)
    assert sim.fc.command_set_mode(sim.t_s, fcm.TAKEOFF).result == Result.DENIED  # disarmed
    assert sim.fc.command_arm(sim.t_s, True).accepted
    assert sim.fc.command_set_mode(sim.t_s, fcm.TAKEOFF).accepted
    sim.advance(sim.ticks_for(4.0))
    assert sim.fc.mode == fcm.HOLD
    assert sim.plant.state.pos_nwu_m[2] == pytest.approx(1.5, abs=0.2)


def test_disarm_in_the_air_needs_the_force_code():
    sim = fc_sim()
    sim.advance(8)
    reply = sim.fc.command_arm(sim.t_s, False)
    assert reply.result == Result.DENIED and "not landed" in reply.reason
    assert sim.fc.armed
    assert sim.fc.command_arm(sim.t_s, False, force=True).accepted
    assert not sim.fc.armed


def test_preflight_auto_disarm_after_arming_without_takeoff():
    sim = fc_sim(airborne=False)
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


def test_no_offboard_loss_is_raised_once_disarmed_on_the_ground():
    sim = fc_sim(airborne=False, noise=False)
    enter_offboard_hovering(sim)
    assert sim.fc.command_arm(sim.t_s, True).accepted
    fly_attitude(sim, 0.2, LEVEL_NED, 0.0)
    assert sim.fc.command_arm(sim.t_s, False).accepted
    sim.fc.take_events()
    quiet_from = sim.t_s
    while sim.t_s < quiet_from + 3.0 * sim.fc.params["COM_OF_LOSS_T"]:
        sim.advance(sim.fc_every)
    texts = [e.text for e in sim.fc.take_events()]
    assert not any("setpoints lost" in t for t in texts), texts
    assert sim.fc.mode == fcm.OFFBOARD and not sim.fc.armed

"""The SITL plant: rigid body, rotors, drag, ground, against hand-derived physics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.frames import rotation_from_quat
from companion.vehicle import default_truth_path, load_vehicle
from sitl.plant import Plant, PlantError, PlantState
from sitl.wind import Wind, WindConfig

VEHICLE = load_vehicle(default_truth_path())
DT = 1e-3


def _no_drag(vehicle=VEHICLE):
    return dataclasses.replace(vehicle, drag_coefficient_n_s2_m2=np.zeros(3))


def _hover_thrusts_by_hand(vehicle=VEHICLE) -> np.ndarray:
    """Eq (2)'s allocation in thrusts F_i = k2 w_i^2: zero torque, thrust = weight."""
    pos = vehicle.motor_positions_flu_m
    s = vehicle.spin_signs
    ratio = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
    alloc = np.array([pos[:, 1], -pos[:, 0], -s * ratio, np.ones(4)])
    return np.linalg.solve(alloc, [0.0, 0.0, 0.0, vehicle.mass_kg * vehicle.gravity_m_s2])


def _command_for_thrusts(thrusts: np.ndarray, vehicle=VEHICLE) -> np.ndarray:
    pwm = [m.curve.pwm_for_thrust_us(f) for m, f in zip(vehicle.motors, thrusts, strict=True)]
    return np.asarray(vehicle.normalized_from_pwm(np.array(pwm, dtype=float)))


def _torque_by_hand(omega: np.ndarray, vehicle=VEHICLE) -> np.ndarray:
    """Sum of r_i x (0, 0, k2 w_i^2) and the yaw reactions -s_i k1 w_i^2, body FLU."""
    torque = np.zeros(3)
    for motor, w in zip(vehicle.motors, omega, strict=True):
        force = np.array([0.0, 0.0, vehicle.k2_n_s2 * w * w])
        torque += np.cross(motor.position_flu_m, force)
        torque[2] -= motor.spin_sign * vehicle.k1_n_m_s2 * w * w
    return torque


def test_torque_free_rotation_with_full_tensor_conserves_momentum_and_energy():
    plant = Plant(VEHICLE)
    inertia = VEHICLE.inertia_kg_m2
    plant.reset(pos_nwu_m=(0.0, 0.0, 1e5), rate_flu_rad_s=(1.0, -2.0, 3.0))

    def momentum_and_energy():
        s = plant.state
        rate = s.rate_flu_rad_s
        return rotation_from_quat(s.quat_nwu_flu) @ inertia @ rate, 0.5 * rate @ inertia @ rate

    h0, e0 = momentum_and_energy()
    plant.advance(10.0, np.zeros(4), armed=False)
    h1, e1 = momentum_and_energy()
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-5
    assert abs(e1 - e0) / e0 < 1e-9
    # the rates did change (the full tensor makes the rotation tumble), so this was a real test
    assert np.linalg.norm(plant.state.rate_flu_rad_s - [1.0, -2.0, 3.0]) > 0.5


def test_fast_tumble_conserves_momentum_and_energy():
    # above 10 rad/s a step turns more than 10 mrad: the exact exponential-map branch
    plant = Plant(VEHICLE)
    inertia = VEHICLE.inertia_kg_m2
    rate0 = np.array([15.0, -10.0, 20.0])
    plant.reset(pos_nwu_m=(0.0, 0.0, 1e5), rate_flu_rad_s=rate0)
    h0 = inertia @ rate0
    e0 = 0.5 * rate0 @ inertia @ rate0
    plant.advance(2.0, np.zeros(4), armed=False)
    s = plant.state
    rate = s.rate_flu_rad_s
    h1 = rotation_from_quat(s.quat_nwu_flu) @ inertia @ rate
    # about 27 rad/s: the attitude update's third-order error shows, still tiny
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 5e-5
    assert abs(0.5 * rate @ inertia @ rate - e0) / e0 < 1e-7


def test_free_fall_follows_minus_g_t_squared_over_two():
    plant = Plant(_no_drag())
    plant.reset(pos_nwu_m=(1.0, 2.0, 100.0))
    plant.advance(2.0, np.zeros(4), armed=False)
    g = VEHICLE.gravity_m_s2
    s = plant.state
    assert s.pos_nwu_m[2] == pytest.approx(100.0 - 0.5 * g * 2.0**2, abs=1e-9)
    assert s.vel_nwu_m_s[2] == pytest.approx(-g * 2.0, abs=1e-9)
    np.testing.assert_allclose(s.pos_nwu_m[:2], [1.0, 2.0], atol=1e-12)
    # an accelerometer in free fall reads nothing
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, 0.0, atol=1e-12)


def test_exact_hover_allocation_holds_position_for_5_s_within_1_cm():
    thrusts = _hover_thrusts_by_hand()
    command = _command_for_thrusts(thrusts)
    plant = Plant(VEHICLE)
    np.testing.assert_allclose(plant.hover_thrusts_n(), thrusts, rtol=1e-12)
    np.testing.assert_allclose(plant.hover_command(), command, rtol=1e-12)
    plant.reset(pos_nwu_m=(0.0, 0.0, 2.0), hovering=True)
    plant.advance(5.0, command, armed=True)
    s = plant.state
    assert np.linalg.norm(s.pos_nwu_m - [0.0, 0.0, 2.0]) < 0.01
    assert np.linalg.norm(s.rate_flu_rad_s) < 1e-6
    np.testing.assert_allclose(s.omega_rad_s, np.sqrt(thrusts / VEHICLE.k2_n_s2), rtol=1e-9)
    np.testing.assert_allclose(
        plant.specific_force_flu_m_s2, [0.0, 0.0, VEHICLE.gravity_m_s2], atol=1e-9
    )


def test_rotor_torques_and_gyroscopic_term_give_the_newton_euler_acceleration():
    # an unbalanced rotor set held at steady speed (so no motor acceleration), body spinning
    omega = np.array([330.0, 350.0, 370.0, 310.0])
    command = _command_for_thrusts(VEHICLE.k2_n_s2 * omega**2)
    rate0 = np.array([0.4, -0.3, 0.2])
    plant = Plant(VEHICLE)
    plant.set_state(
        PlantState(
            pos_nwu_m=np.array([0.0, 0.0, 50.0]),
            vel_nwu_m_s=np.zeros(3),
            quat_nwu_flu=np.array([1.0, 0.0, 0.0, 0.0]),
            rate_flu_rad_s=rate0,
            omega_rad_s=omega,
            on_ground=False,
        )
    )
    plant.step(command, armed=True)
    np.testing.assert_allclose(plant.state.omega_rad_s, omega, rtol=1e-9)
    inertia = VEHICLE.inertia_kg_m2
    h = np.array([0.0, 0.0, VEHICLE.motor_inertia_kg_m2 * VEHICLE.spin_signs @ omega])
    expected = np.linalg.solve(
        inertia, _torque_by_hand(omega) - np.cross(rate0, inertia @ rate0 + h)
    )
    measured = (plant.state.rate_flu_rad_s - rate0) / DT
    np.testing.assert_allclose(measured, expected, rtol=2e-3)


def test_ccw_rotors_yaw_the_vehicle_clockwise():
    # eq (2): U3 = k1 (-w1^2 - w2^2 + w3^2 + w4^2); motors 1 and 2 spin ccw
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 10.0), hovering=True)
    thrusts = _hover_thrusts_by_hand() * np.array([1.02, 1.02, 1.0, 1.0])
    plant.advance(0.05, _command_for_thrusts(thrusts), armed=True)
    assert plant.state.rate_flu_rad_s[2] < -0.05


def test_motor_lag_step_response_has_the_vehicle_time_constant():
    plant = Plant(VEHICLE)
    plant.reset()  # on the ground: the rotors spin, the body stays put
    low = VEHICLE.k2_n_s2 * np.full(4, 200.0) ** 2
    high = VEHICLE.k2_n_s2 * np.full(4, 300.0) ** 2
    plant.advance(1.0, _command_for_thrusts(low), armed=True)
    np.testing.assert_allclose(plant.state.omega_rad_s, 200.0, rtol=1e-9)
    tau = VEHICLE.time_constant_s
    plant.advance(tau, _command_for_thrusts(high), armed=True)
    expected = 300.0 + (200.0 - 300.0) * math.exp(-1.0)
    np.testing.assert_allclose(plant.state.omega_rad_s, expected, rtol=1e-6)
    assert plant.state.on_ground


def test_motor_limits_while_armed_and_spin_down_when_disarmed():
    plant = Plant(VEHICLE)
    plant.reset()
    plant.advance(0.5, np.zeros(4), armed=True)
    idle = [math.sqrt(m.curve.thrust_n[0] / VEHICLE.k2_n_s2) for m in VEHICLE.motors]
    # the curve's lowest thrust, never below the lower limit
    np.testing.assert_allclose(
        plant.state.omega_rad_s, np.maximum(idle, VEHICLE.omega_min_rad_s), rtol=1e-6
    )
    assert np.all(plant.state.omega_rad_s >= VEHICLE.omega_min_rad_s * (1 - 1e-9))
    plant.advance(0.5, np.ones(4) * 5.0, armed=True)  # clipped to full command
    assert np.all(plant.state.omega_rad_s <= VEHICLE.omega_max_rad_s + 1e-9)
    plant.advance(1.0, np.ones(4), armed=False)
    assert np.all(plant.state.omega_rad_s < 1e-6 * VEHICLE.omega_max_rad_s)


def test_drag_opposes_the_velocity_relative_to_the_air_per_body_axis():
    plant = Plant(VEHICLE)
    yaw = 0.7
    plant.reset(pos_nwu_m=(0.0, 0.0, 50.0), yaw_rad=yaw, vel_nwu_m_s=(4.0, -3.0, 1.0))
    plant.step(np.zeros(4), armed=False)
    s = plant.state
    rot = rotation_from_quat(s.quat_nwu_flu)
    # the step's velocity is the mean of start and end to first order; use the start
    air_flu = rot.T @ np.array([4.0, -3.0, 1.0])
    expected = -VEHICLE.drag_coefficient_n_s2_m2 * air_flu * np.abs(air_flu) / VEHICLE.mass_kg
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, expected, rtol=1e-2)
    assert plant.specific_force_flu_m_s2 @ air_flu < 0.0


def test_still_vehicle_in_wind_is_pushed_downwind():
    # an east wind (from pi/2) blows towards the west, +y NWU
    wind = Wind(
        WindConfig.from_mean_speed(6.0, heading_from_rad=math.pi / 2), np.random.default_rng(0)
    )
    plant = Plant(VEHICLE, wind=wind)
    plant.reset(pos_nwu_m=(0.0, 0.0, 30.0), hovering=True)
    plant.step(plant.hover_command(), armed=True)
    wind_now = plant.wind_nwu_m_s
    assert wind_now[1] > 5.0 and abs(wind_now[0]) < 1e-9
    rot = rotation_from_quat(plant.state.quat_nwu_flu)
    drag_nwu = rot @ plant.specific_force_flu_m_s2 - [0.0, 0.0, VEHICLE.gravity_m_s2]
    assert drag_nwu[1] > 0.0
    plant.advance(1.0, plant.hover_command(), armed=True)
    assert plant.state.vel_nwu_m_s[1] > 0.5


def test_resting_on_the_ground_does_not_sink_or_slide_and_lifts_off_above_weight():
    plant = Plant(VEHICLE)
    plant.reset(yaw_rad=0.3)
    below = _command_for_thrusts(_hover_thrusts_by_hand() * 0.9)
    plant.advance(2.0, below, armed=True)
    s = plant.state
    assert s.on_ground and s.pos_nwu_m[2] == 0.0
    np.testing.assert_allclose(s.vel_nwu_m_s, 0.0, atol=0.0)
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, [0.0, 0.0, VEHICLE.gravity_m_s2])
    above = _command_for_thrusts(_hover_thrusts_by_hand() * 1.1)
    plant.advance(1.0, above, armed=True)
    assert not plant.state.on_ground and plant.state.pos_nwu_m[2] > 0.1


def test_landing_is_inelastic_and_never_sinks():
    plant = Plant(_no_drag())
    plant.reset(pos_nwu_m=(0.0, 0.0, 1.0), quat_nwu_flu=(0.99, 0.1, 0.05, 0.0))
    heights = []
    for _ in range(2000):
        plant.step(np.zeros(4), armed=False)
        heights.append(plant.state.pos_nwu_m[2])
    assert min(heights) >= 0.0
    assert plant.state.on_ground and heights[-1] == 0.0
    assert plant.last_touchdown_speed_m_s == pytest.approx(
        math.sqrt(2 * VEHICLE.gravity_m_s2 * 1.0), rel=1e-3
    )
    # settled level, no bounce after touchdown
    q = plant.state.quat_nwu_flu
    assert abs(q[1]) < 1e-12 and abs(q[2]) < 1e-12
    first_contact = heights.index(0.0)
    assert all(h == 0.0 for h in heights[first_contact:])


def test_step_and_advance_agree():
    a, b = Plant(VEHICLE), Plant(VEHICLE)
    for p in (a, b):
        p.reset(pos_nwu_m=(0.0, 0.0, 5.0), hovering=True, rate_flu_rad_s=(0.1, 0.2, -0.1))
    cmd = a.hover_command() * 1.01
    a.advance(0.1, cmd, armed=True)
    for _ in range(100):
        b.step(cmd, armed=True)
    sa, sb = a.state, b.state
    for name in ("pos_nwu_m", "vel_nwu_m_s", "quat_nwu_flu", "rate_flu_rad_s", "omega_rad_s"):
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
    assert a.t_s == pytest.approx(0.1)


def test_advance_steps_with_a_list_equals_single_steps_in_turbulence():
    def plant(seed: int) -> Plant:
        wind = Wind(WindConfig.preset("moderate", mean_speed_m_s=3.0), np.random.default_rng(seed))
        p = Plant(VEHICLE, wind=wind)
        p.reset(pos_nwu_m=(0.0, 0.0, 5.0), hovering=True, rate_flu_rad_s=(0.1, 0.2, -0.1))
        return p

    a, b = plant(7), plant(7)
    hover = a.hover_command()
    for k in range(50):
        cmd = hover * (1.0 + 0.02 * math.sin(0.3 * k))
        # chunks that do not line up with any internal update period
        n = 1 + k % 5
        a.advance_steps(n, cmd.tolist(), True)
        for _ in range(n):
            b.step(cmd, armed=True)
    sa, sb = a.state, b.state
    for name in ("pos_nwu_m", "vel_nwu_m_s", "quat_nwu_flu", "rate_flu_rad_s", "omega_rad_s"):
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
    np.testing.assert_array_equal(a.wind_nwu_m_s, b.wind_nwu_m_s)
    with pytest.raises(PlantError):
        a.advance_steps(-1, hover.tolist(), True)
    with pytest.raises(PlantError):
        a.advance_steps(1, [0.5, math.nan, 0.5, 0.5], True)


def test_runs_are_deterministic_for_a_seed():
    def fly(seed: int) -> np.ndarray:
        wind = Wind(WindConfig.preset("moderate", mean_speed_m_s=3.0), np.random.default_rng(seed))
        plant = Plant(VEHICLE, wind=wind)
        plant.reset(pos_nwu_m=(0.0, 0.0, 10.0), hovering=True)
        plant.advance(1.0, plant.hover_command(), armed=True)
        return plant.state.pos_nwu_m

    np.testing.assert_array_equal(fly(3), fly(3))
    assert np.linalg.norm(fly(3) - fly(4)) > 1e-3


def test_bad_input_is_rejected_and_changes_nothing():
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 3.0), hovering=True)
    before = plant.state
    with pytest.raises(PlantError, match="finite"):
        plant.step(np.array([0.5, np.nan, 0.5, 0.5]), armed=True)
    with pytest.raises(PlantError, match="4 entries"):
        plant.step(np.array([0.5, 0.5, 0.5]), armed=True)
    after = plant.state
    np.testing.assert_array_equal(before.pos_nwu_m, after.pos_nwu_m)
    assert plant.t_s == 0.0
    with pytest.raises(PlantError, match="ground"):
        plant.reset(pos_nwu_m=(0.0, 0.0, -1.0))
    with pytest.raises(PlantError, match="physics_rate_hz"):
        Plant(VEHICLE, physics_rate_hz=0.0)
    with pytest.raises(PlantError, match="duration_s"):
        plant.advance(float("inf"), np.zeros(4), armed=True)


def test_state_is_a_copy():
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 3.0), hovering=True)
    s = plant.state
    s.pos_nwu_m[:] = 99.0
    assert plant.state.pos_nwu_m[2] == 3.0

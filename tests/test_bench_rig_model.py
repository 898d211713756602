"""The virtual rig's physics: motor lag, thrust from the vehicle's truth, sensor loading."""

import numpy as np
import pytest

from bench import rig_model
from companion.vehicle import default_truth_path, load_vehicle


@pytest.fixture(scope="module")
def truth():
    return rig_model.make_rig_truth(load_vehicle(default_truth_path()), np.random.default_rng(0))


def test_truth_grid_is_the_vehicle_files_curve(truth):
    vehicle = load_vehicle(default_truth_path())
    grid = truth.truth_grid_n()
    assert set(grid) == {"1", "2", "3", "4"}
    for m in vehicle.motors:
        expected = [m.curve.thrust_at_pwm_n(p) for p in rig_model.PWM_GRID_US]
        assert grid[str(m.index)] == pytest.approx(expected)


def test_the_rigs_motors_have_the_vehicle_files_k2_and_yaw_torque_ratio(truth):
    # The bench measures the motors the SITL flies: one k1 and one k2, as in the file.
    vehicle = load_vehicle(default_truth_path())
    np.testing.assert_allclose(truth.k2_n_s2, vehicle.k2_n_s2)
    np.testing.assert_allclose(truth.torque_ratio_m, vehicle.k1_n_m_s2 / vehicle.k2_n_s2)


def test_thrust_follows_the_command_with_a_first_order_lag(truth):
    state = rig_model.initial_rig_state(truth)
    pwm = np.array([1600.0, 1000.0, 1000.0, 1000.0])
    tau = truth.tau_s[0]
    state = rig_model.advance(truth, state, pwm, True, tau)
    target = truth.static_thrust_n(1, 1600.0)
    assert state.thrust_n[0] == pytest.approx(target * (1 - np.exp(-1)), rel=1e-6)
    state = rig_model.advance(truth, state, pwm, True, 20 * tau)
    assert state.thrust_n[0] == pytest.approx(target, rel=1e-6)
    state = rig_model.advance(truth, state, pwm, False, 20 * tau)
    assert state.thrust_n[0] == pytest.approx(0.0, abs=1e-6)


def test_thrust_presses_only_its_own_stations_sensors(truth):
    rng = np.random.default_rng(1)
    state = rig_model.initial_rig_state(truth)
    idle = np.mean([rig_model.read(truth, state, 0, rng).adc for _ in range(50)], axis=0)
    pwm = np.array([1000.0, 1800.0, 1000.0, 1000.0])
    state = rig_model.advance(truth, state, pwm, True, 1.0)
    busy = np.mean([rig_model.read(truth, state, 2, rng).adc for _ in range(50)], axis=0)
    rise = busy - idle
    assert np.all(rise[2:4] > 100)
    assert np.all(np.abs(np.delete(rise, [2, 3])) < 5)


def test_rpm_and_torque_follow_k2_and_the_torque_ratio(truth):
    rng = np.random.default_rng(2)
    state = rig_model.initial_rig_state(truth)
    state = rig_model.advance(truth, state, np.array([1700.0, 1000, 1000, 1000]), True, 2.0)
    reading = rig_model.read(truth, state, 1, rng)
    thrust = state.thrust_n[0]
    omega = reading.rpm * 2 * np.pi / 60
    assert truth.k2_n_s2[0] * omega**2 == pytest.approx(thrust, rel=0.02)
    assert reading.torque_unm * 1e-6 == pytest.approx(truth.torque_ratio_m[0] * thrust, rel=0.05)

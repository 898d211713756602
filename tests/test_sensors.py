"""Sensors: noise and bias figures, independence of the streams, exactness when ideal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.frames import quat_from_euler
from companion.vehicle import default_truth_path, load_vehicle
from sitl.plant import Plant, PlantState
from sitl.sensors import SensorConfig, SensorError, Sensors

STATE = PlantState(
    pos_nwu_m=np.array([1.0, -2.0, 3.0]),
    vel_nwu_m_s=np.array([0.5, 0.25, -0.125]),
    quat_nwu_flu=quat_from_euler(np.array([0.1, -0.2, 0.3])),
    rate_flu_rad_s=np.array([0.01, -0.02, 0.03]),
    omega_rad_s=np.full(4, 340.0),
    on_ground=False,
)
SPECIFIC_FORCE = np.array([0.1, -0.2, 9.8])
RATE_HZ = 250.0


def _samples(config: SensorConfig, n: int, seed: int = 0):
    sensors = Sensors(config, np.random.default_rng(seed))
    return sensors, [sensors.measure(k / RATE_HZ, STATE, SPECIFIC_FORCE) for k in range(n)]


def _rotation_angles(measured: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Small body-frame rotation vectors taking each truth quaternion to the measured one."""
    w, x, y, z = truth
    conj = np.array([w, -x, -y, -z])
    out = []
    for q in measured:
        a1, b1, c1, d1 = conj
        a2, b2, c2, d2 = q
        dq = np.array(
            [
                a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2,
                a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2,
                a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2,
                a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2,
            ]
        )
        out.append(2.0 * dq[1:] * np.sign(dq[0]))
    return np.array(out)


def test_ideal_sensors_return_the_truth():
    _, samples = _samples(SensorConfig.ideal(), 10)
    for m in samples:
        np.testing.assert_array_equal(m.gyro_flu_rad_s, STATE.rate_flu_rad_s)
        np.testing.assert_array_equal(m.accel_flu_m_s2, SPECIFIC_FORCE)
        np.testing.assert_array_equal(m.pos_nwu_m, STATE.pos_nwu_m)
        np.testing.assert_array_equal(m.vel_nwu_m_s, STATE.vel_nwu_m_s)
        np.testing.assert_allclose(m.quat_nwu_flu, STATE.quat_nwu_flu, atol=1e-15)
    assert samples[3].t_s == pytest.approx(3 / RATE_HZ)


def test_default_noise_matches_the_configured_figures():
    config = SensorConfig()
    _, samples = _samples(config, 4000)
    pos = np.array([m.pos_nwu_m for m in samples])
    vel = np.array([m.vel_nwu_m_s for m in samples])
    gyro = np.array([m.gyro_flu_rad_s for m in samples])
    accel = np.array([m.accel_flu_m_s2 for m in samples])
    np.testing.assert_allclose(pos.std(axis=0), config.position_noise_m, rtol=0.08)
    np.testing.assert_allclose(vel.std(axis=0), config.velocity_noise_m_s, rtol=0.08)
    np.testing.assert_allclose(pos.mean(axis=0), STATE.pos_nwu_m, atol=4 * 0.002 / math.sqrt(4000))
    # white noise over the slowly walking bias: the sample-to-sample differences show it
    np.testing.assert_allclose(
        np.diff(gyro, axis=0).std(axis=0), math.sqrt(2) * config.gyro_noise_rad_s, rtol=0.08
    )
    np.testing.assert_allclose(
        np.diff(accel, axis=0).std(axis=0), math.sqrt(2) * config.accel_noise_m_s2, rtol=0.08
    )
    angles = _rotation_angles(np.array([m.quat_nwu_flu for m in samples]), STATE.quat_nwu_flu)
    np.testing.assert_allclose(angles.std(axis=0), config.attitude_noise_rad, rtol=0.08)
    for m in samples[:50]:
        assert np.linalg.norm(m.quat_nwu_flu) == pytest.approx(1.0, abs=1e-12)


def test_turn_on_bias_offsets_the_imu():
    config = SensorConfig(
        gyro_noise_rad_s=0.0,
        gyro_bias_walk_rad_s_sqrt_s=0.0,
        accel_noise_m_s2=0.0,
        accel_bias_walk_m_s2_sqrt_s=0.0,
        gyro_bias_rad_s=0.01,
        accel_bias_m_s2=0.1,
    )
    sensors, samples = _samples(config, 5)
    gyro_bias = sensors.gyro_bias_flu_rad_s
    assert np.linalg.norm(gyro_bias) > 0.0
    for m in samples:
        np.testing.assert_allclose(m.gyro_flu_rad_s, STATE.rate_flu_rad_s + gyro_bias, atol=1e-15)
        np.testing.assert_allclose(
            m.accel_flu_m_s2, SPECIFIC_FORCE + sensors.accel_bias_flu_m_s2, atol=1e-15
        )
    # across many units the biases spread with the configured std
    biases = np.array(
        [Sensors(config, np.random.default_rng(s)).gyro_bias_flu_rad_s for s in range(400)]
    )
    assert biases.std() == pytest.approx(0.01, rel=0.1)


def test_bias_random_walk_grows_with_the_square_root_of_time():
    walk = 0.01
    config = SensorConfig.ideal()
    config = SensorConfig(**{**config.__dict__, "gyro_bias_walk_rad_s_sqrt_s": walk})
    finals = []
    for seed in range(300):
        sensors = Sensors(config, np.random.default_rng(seed))
        for k in range(101):  # 100 intervals of 40 ms: 4 s
            m = sensors.measure(k * 0.04, STATE, SPECIFIC_FORCE)
        finals.append(m.gyro_flu_rad_s - STATE.rate_flu_rad_s)
    assert np.std(finals) == pytest.approx(walk * math.sqrt(4.0), rel=0.1)


def test_each_sensor_has_its_own_stream():
    noisy = SensorConfig()
    quiet_gyro = SensorConfig(gyro_noise_rad_s=0.0, gyro_bias_rad_s=0.0)
    _, a = _samples(noisy, 20, seed=7)
    _, b = _samples(quiet_gyro, 20, seed=7)
    for ma, mb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ma.pos_nwu_m, mb.pos_nwu_m)
        np.testing.assert_array_equal(ma.accel_flu_m_s2, mb.accel_flu_m_s2)
        assert not np.array_equal(ma.gyro_flu_rad_s, mb.gyro_flu_rad_s)


def test_measurements_are_deterministic_for_a_seed():
    _, a = _samples(SensorConfig(), 50, seed=3)
    _, b = _samples(SensorConfig(), 50, seed=3)
    _, c = _samples(SensorConfig(), 50, seed=4)
    assert all(np.array_equal(x.pos_nwu_m, y.pos_nwu_m) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[-1].pos_nwu_m, c[-1].pos_nwu_m)


def test_accelerometer_reads_plus_g_at_rest_on_the_ground():
    plant = Plant(load_vehicle(default_truth_path()))
    plant.reset()
    plant.advance(0.1, np.zeros(4), armed=False)
    sensors = Sensors(SensorConfig.ideal(), np.random.default_rng(0))
    m = sensors.measure(plant.t_s, plant.state, plant.specific_force_flu_m_s2)
    np.testing.assert_allclose(m.accel_flu_m_s2, [0.0, 0.0, 9.8])


def test_measuring_a_plant_directly_gives_the_same_numbers():
    wind = None
    plant = Plant(load_vehicle(default_truth_path()), wind)
    plant.reset(pos_nwu_m=(1.0, 2.0, 3.0), hovering=True, rate_flu_rad_s=(0.1, -0.2, 0.3))
    plant.advance(0.05, plant.hover_command() * 1.02, armed=True)
    a = Sensors(SensorConfig(), np.random.default_rng(9))
    b = Sensors(SensorConfig(), np.random.default_rng(9))
    for _ in range(3):
        plant.advance(0.004, plant.hover_command(), armed=True)
        ma = a.measure(plant.t_s, plant.state, plant.specific_force_flu_m_s2)
        mb = b.measure_plant(plant)
        assert ma.t_s == mb.t_s
        for name in (
            "gyro_flu_rad_s",
            "accel_flu_m_s2",
            "pos_nwu_m",
            "vel_nwu_m_s",
            "quat_nwu_flu",
        ):
            np.testing.assert_array_equal(getattr(ma, name), getattr(mb, name))


def test_bad_requests_are_rejected():
    sensors = Sensors(SensorConfig(), np.random.default_rng(0))
    sensors.measure(1.0, STATE, SPECIFIC_FORCE)
    with pytest.raises(SensorError, match="backwards"):
        sensors.measure(0.5, STATE, SPECIFIC_FORCE)
    with pytest.raises(SensorError, match="finite"):
        sensors.measure(float("nan"), STATE, SPECIFIC_FORCE)
    with pytest.raises(SensorError, match="specific_force"):
        sensors.measure(2.0, STATE, np.zeros(2))
    with pytest.raises(SensorError, match="position_noise_m"):
        SensorConfig(position_noise_m=-1.0)

"""Wind: the log-profile mean and Dryden turbulence, against sigma and Dryden's correlations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from sitl.wind import (
    FOOT_M,
    KARMAN,
    KNOT_M_S,
    REFERENCE_HEIGHT_M,
    Wind,
    WindConfig,
    WindConfigError,
    mil_f_8785c_low_altitude,
    second_order_coefficients,
)

# explicit turbulence with short scales, seen by a vehicle flying north at 10 m/s in still
# air: time scales T = L / V of 0.1, 0.15 and 0.05 s, so a few minutes give tight statistics
SIGMA = (1.0, 2.0, 0.5)
LENGTH = (1.0, 1.5, 0.5)
SPEED = 10.0
EXPLICIT = WindConfig(sigma_m_s=SIGMA, length_m=LENGTH)


def _series(config: WindConfig, dt: float, n: int, seed: int = 1, vel=(SPEED, 0.0, 0.0)):
    wind = Wind(config, np.random.default_rng(seed))
    step = wind.step_floats
    return np.array([step(dt, 5.0, *vel) for _ in range(n)])


def _autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_log_profile_mean_at_a_height_and_the_heading_convention():
    config = WindConfig(friction_velocity_m_s=0.5, roughness_m=0.03, heading_from_rad=math.pi / 2)
    wind = Wind(config, np.random.default_rng(0))
    expected = 0.5 / KARMAN * math.log((10.0 + 0.03) / 0.03)
    assert config.mean_speed_at(10.0) == pytest.approx(expected, rel=1e-12)
    # from the east (pi/2 clockwise from north) means blowing towards the west, +y NWU
    np.testing.assert_allclose(
        wind.mean_nwu_m_s([0.0, 0.0, 10.0]), [0.0, expected, 0.0], atol=1e-12
    )
    out = wind.step(1e-3, np.array([3.0, 4.0, 10.0]), np.zeros(3), np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(out, [0.0, expected, 0.0], atol=1e-12)
    # a north wind blows towards the south
    north = Wind(WindConfig(friction_velocity_m_s=0.5), np.random.default_rng(0))
    assert north.mean_nwu_m_s([0.0, 0.0, 10.0])[0] < 0.0
    assert config.mean_speed_at(0.0) == 0.0 and config.mean_speed_at(-3.0) == 0.0


def test_from_mean_speed_blows_that_speed_at_the_reference_height():
    config = WindConfig.from_mean_speed(7.0, heading_from_rad=1.0)
    assert config.mean_speed_at(REFERENCE_HEIGHT_M) == pytest.approx(7.0, rel=1e-12)
    assert not config.turbulent


def test_presets_use_mil_f_8785c_low_altitude_figures():
    config = WindConfig.preset("moderate")
    assert config.turbulence_w20_m_s == pytest.approx(30 * KNOT_M_S)
    (su, sv, sw), (lu, lv, lw) = config.intensities(20 * FOOT_M)
    base = 0.177 + 0.000823 * 20
    assert sw == pytest.approx(0.1 * 30 * KNOT_M_S)
    assert su == sv == pytest.approx(sw / base**0.4)
    assert lw == pytest.approx(20 * FOOT_M)
    assert lu == lv == pytest.approx(20 / base**1.2 * FOOT_M)
    # below 10 ft the figures are those of 10 ft
    assert mil_f_8785c_low_altitude(0.5, 10.0) == mil_f_8785c_low_altitude(10 * FOOT_M, 10.0)
    assert not WindConfig.preset("none").turbulent
    with pytest.raises(WindConfigError, match="preset"):
        WindConfig.preset("hurricane")


@pytest.mark.parametrize("dt", [1e-3, 20e-3])
def test_turbulence_std_matches_sigma_for_any_step(dt):
    samples = _series(EXPLICIT, dt, round(300.0 / dt))
    std = samples.std(axis=0)
    # axes: u is downwind (the default north wind blows towards -x), v along y, w up
    np.testing.assert_allclose(std, SIGMA, rtol=0.05)


def test_preset_turbulence_std_matches_its_sigma():
    config = WindConfig.preset("light")
    (su, sv, sw), _ = config.intensities(5.0)
    samples = _series(config, 0.05, 200_000, vel=(20.0, 0.0, 0.0))
    np.testing.assert_allclose(samples.std(axis=0), [su, sv, sw], rtol=0.06)


def test_autocorrelation_matches_dryden():
    dt = 5e-3
    samples = _series(EXPLICIT, dt, 120_000)
    for lag_s in (0.05, 0.1, 0.2):
        lag = round(lag_s / dt)
        r_u = math.exp(-SPEED * lag_s / LENGTH[0])
        assert _autocorrelation(samples[:, 0], lag) == pytest.approx(r_u, abs=0.03)
        for axis in (1, 2):
            x = SPEED * lag_s / LENGTH[axis]
            expected = (1.0 - x / 2.0) * math.exp(-x)
            assert _autocorrelation(samples[:, axis], lag) == pytest.approx(expected, abs=0.03)


def test_hovering_vehicle_meets_turbulence_at_the_airspeed_floor():
    config = WindConfig(sigma_m_s=SIGMA, length_m=(0.1, 0.1, 0.1), airspeed_floor_m_s=1.0)
    dt = 5e-3
    samples = _series(config, dt, 100_000, vel=(0.0, 0.0, 0.0))
    np.testing.assert_allclose(samples.std(axis=0), SIGMA, rtol=0.06)
    # correlation time L / V_min = 0.1 s
    assert _autocorrelation(samples[:, 0], 20) == pytest.approx(math.exp(-1.0), abs=0.04)


def test_turbulence_is_seeded_and_deterministic():
    a = _series(EXPLICIT, 1e-3, 2000, seed=5)
    b = _series(EXPLICIT, 1e-3, 2000, seed=5)
    c = _series(EXPLICIT, 1e-3, 2000, seed=6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_no_turbulence_gives_exactly_the_mean():
    config = WindConfig.from_mean_speed(5.0)
    samples = _series(config, 1e-3, 100)
    assert np.all(samples == samples[0])
    assert samples[0][0] < -4.0


def test_second_order_coefficients_match_matrix_exponential_and_van_loan():
    a = np.array([[0.0, 1.0], [-1.0, -2.0]])
    b = np.array([[0.0], [1.0]])
    for tau in (1e-5, 1e-3, 0.04, 0.06, 0.5, 3.0):
        f11, f12, f21, f22, l11, l21, l22 = second_order_coefficients(tau)
        # Van Loan: expm([[-A, B B^T], [0, A^T]] tau) holds F and F^-1 Q
        m = np.zeros((4, 4))
        m[:2, :2] = -a
        m[:2, 2:] = b @ b.T
        m[2:, 2:] = a.T
        e = expm(m * tau)
        f = e[2:, 2:].T
        q = f @ e[:2, 2:]
        np.testing.assert_allclose([[f11, f12], [f21, f22]], f, rtol=1e-12, atol=1e-15)
        chol = np.array([[l11, 0.0], [l21, l22]])
        np.testing.assert_allclose(chol @ chol.T, q, rtol=1e-9, atol=1e-18)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=1e-7, max_value=30.0))
def test_discrete_filter_keeps_the_unit_output_variance_for_any_step(tau):
    # stationary covariance I/4 maps to itself: F P F^T + L L^T = P, output variance c P c^T = 1
    f11, f12, f21, f22, l11, l21, l22 = second_order_coefficients(tau)
    f = np.array([[f11, f12], [f21, f22]])
    chol = np.array([[l11, 0.0], [l21, l22]])
    p = np.eye(2) / 4.0
    np.testing.assert_allclose(f @ p @ f.T + chol @ chol.T, p, atol=1e-12)
    c = np.array([1.0, math.sqrt(3.0)])
    assert c @ p @ c == pytest.approx(1.0)


def test_bad_configuration_names_the_entry():
    with pytest.raises(WindConfigError, match="roughness_m"):
        WindConfig(roughness_m=0.0)
    with pytest.raises(WindConfigError, match="friction_velocity_m_s"):
        WindConfig(friction_velocity_m_s=-1.0)
    with pytest.raises(WindConfigError, match="together"):
        WindConfig(sigma_m_s=(1.0, 1.0, 1.0))
    with pytest.raises(WindConfigError, match="length_m"):
        WindConfig(sigma_m_s=(1.0, 1.0, 1.0), length_m=(1.0, 0.0, 1.0))
    with pytest.raises(WindConfigError, match="heading"):
        WindConfig(heading_from_rad=float("nan"))
    wind = Wind(EXPLICIT, np.random.default_rng(0))
    with pytest.raises(WindConfigError, match="dt_s"):
        wind.step_floats(0.0, 1.0, 0.0, 0.0, 0.0)

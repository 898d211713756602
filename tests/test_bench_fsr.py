"""FSR-402 model, voltage divider and power-law calibration (pure functions)."""

import numpy as np
import pytest

from bench import fsr
from bench.errors import CalibrationError


def _params(**kw):
    return fsr.FsrParams(r_at_1n_ohm=np.array([8000.0]), exponent=np.array([0.9]), **kw)


def test_below_turn_on_the_sensor_is_open_above_it_a_power_law():
    p = _params()
    r = fsr.resistance_ohm(p, np.array([0.1]))
    assert r[0] >= 1e7
    r1, r2 = fsr.resistance_ohm(p, np.array([1.0])), fsr.resistance_ohm(p, np.array([2.0]))
    assert r1[0] == pytest.approx(8000.0)
    assert np.log(r1[0] / r2[0]) / np.log(2.0) == pytest.approx(0.9)


def test_divider_reading_inverts_to_the_resistance_within_one_count():
    r = np.array([2000.0, 8000.0, 30000.0])
    adc = fsr.divider_adc(r, 10000.0)
    back = fsr.resistance_from_adc(adc, 10000.0, 1023)
    per_count = 10000.0 * 1023 / adc**2
    assert np.all(np.abs(back - r) <= per_count)
    assert np.isinf(fsr.resistance_from_adc(np.array([0]), 10000.0, 1023))[0]


def _ramp(p, forces, dt=0.01):
    state = fsr.initial_state(1)
    felt = []
    for f in forces:
        state = fsr.fsr_step(p, state, np.array([f]), dt)
        felt.append(fsr.felt_force_n(p, state)[0])
    return np.array(felt)


def test_hysteresis_reads_low_loading_high_unloading_about_ten_percent():
    p = _params(creep=0.0)
    up = np.linspace(0.0, 3.0, 61)
    felt = _ramp(p, np.concatenate([up, up[::-1]]))
    at_half_up, at_half_down = felt[30], felt[-31]
    assert at_half_up < 1.5 < at_half_down
    assert (at_half_down - at_half_up) / 1.5 == pytest.approx(0.10, abs=0.01)


def test_creep_raises_the_reading_under_a_constant_load():
    p = _params(hysteresis=0.0, creep=0.05, creep_tau_s=10.0)
    felt = _ramp(p, [2.0] * 2000, dt=0.01)
    assert felt[0] == pytest.approx(2.0, rel=1e-3)
    assert felt[-1] == pytest.approx(2.0 * (1 + 0.05 * (1 - np.exp(-2.0))), rel=1e-3)


def test_part_to_part_spread_is_about_six_percent():
    params = fsr.sample_fsr_params(np.random.default_rng(3), 2000)
    spread = np.std(params.r_at_1n_ohm) / np.mean(params.r_at_1n_ohm)
    assert spread == pytest.approx(fsr.PART_SPREAD, rel=0.15)


def test_power_law_fit_recovers_the_exponent_and_reports_hysteresis():
    p = _params(creep=0.0)
    loads = np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 2.5, 2.0, 1.5, 1.0, 0.5])
    loading = np.array([True] * 6 + [False] * 5)
    state = fsr.initial_state(1)
    resistances = []
    for f in loads:
        state = fsr.fsr_step(p, state, np.array([f]), 0.5)
        resistances.append(fsr.resistance_ohm(p, fsr.felt_force_n(p, state))[0])
    fit = fsr.fit_power_law(loads, np.array(resistances), loading)
    assert fit.b == pytest.approx(-1 / 0.9, rel=0.01)
    assert fit.hysteresis_rel == pytest.approx(0.10, abs=0.015)
    assert fit.residual_rms_rel < 0.01
    assert fit.force_n(np.array([8000.0]))[0] == pytest.approx(1.0, rel=0.03)


def test_power_law_fit_refuses_too_few_loaded_points():
    with pytest.raises(CalibrationError, match="3 loaded points"):
        fsr.fit_power_law(np.array([0.5, 1.0]), np.array([10000.0, 8000.0]))

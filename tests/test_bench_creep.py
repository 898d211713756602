"""The creep of a dwell, fitted on numbers: the first-order low pass, kappa and tau."""

import numpy as np
import pytest

from bench.creep import CreepFit, creep_n, fit_creep, low_passed
from bench.errors import CalibrationError

PERIOD_S = 0.01


def _run(kappa, tau_s, rng, dwell_n=3.0, dwell_s=6.0, noise_n=0.005):
    """A tare, a dwell at ``dwell_n`` and the steps after it, read with creep and noise."""
    t_s = np.arange(0.0, 1.0 + dwell_s + 4.0, PERIOD_S)
    force = np.where(t_s < 1.0, 0.0, np.where(t_s < 1.0 + dwell_s, dwell_n, 1.0))
    read = force + kappa * low_passed(t_s, force, tau_s)
    read = read + noise_n * rng.standard_normal(t_s.size)
    return t_s, read, (t_s >= 1.0) & (t_s < 1.0 + dwell_s), force


def test_the_low_pass_of_a_held_step_rises_by_its_time_constant():
    t_s = np.arange(0.0, 5.0, 0.001)
    level = low_passed(t_s, np.ones_like(t_s), 1.0)
    assert level[0] == 0.0
    assert level[1000] == pytest.approx(1 - np.exp(-1), rel=1e-3)
    assert level[-1] == pytest.approx(1 - np.exp(-5), rel=1e-3)


def test_a_dwell_a_time_constant_long_gives_kappa_and_tau_and_the_creep_carried():
    rng = np.random.default_rng(3)
    # Measured: tau +5 %, kappa +2..+4 %; with four times the noise (0.02 N, the rig's
    # FSRs on a 3 N dwell of 600 samples) tau +41 % and kappa +20..+30 %: tau is what
    # a dwell one time constant long measures worst.
    runs = [_run(0.02, 6.0, rng) for _ in range(4)]
    fits = fit_creep([(t, r, d) for t, r, d, _ in runs])
    assert {f.tau_s for f in fits} == {fits[0].tau_s}  # one sensor kind, one tau
    assert fits[0].tau_s == pytest.approx(6.0, rel=0.15)
    for fit, (t_s, read, _, force) in zip(fits, runs, strict=True):
        assert fit.kappa == pytest.approx(0.02, rel=0.1)
        after = t_s > 8.0  # the steps after the dwell: the creep it left is taken out
        left = read[after] - creep_n(t_s, read, fit)[after] - force[after]
        assert abs(np.mean(left)) < 0.1 * np.mean(read[after] - force[after])


def test_a_dwell_too_short_or_without_thrust_is_a_clear_error():
    t_s = np.arange(0.0, 1.0, PERIOD_S)
    with pytest.raises(CalibrationError, match="needs 20 samples"):
        fit_creep([(t_s, np.ones_like(t_s), t_s < 0.1)])
    with pytest.raises(CalibrationError, match="no thrust"):
        fit_creep([(t_s, np.zeros_like(t_s), t_s < 0.5)])


def test_a_creep_fit_says_its_units_in_json():
    fit = CreepFit(kappa=0.02, tau_s=6.0, residual_rms_n=0.01, step_share=0.015)
    assert fit.to_dict() == {"kappa": 0.02, "tau_s": 6.0, "residual_rms_n": 0.01,
                             "step_share_pct": pytest.approx(1.5)}  # fmt: skip

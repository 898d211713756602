"""Thrust-curve fits on synthetic sweeps with known answers."""

from dataclasses import replace

import numpy as np
import pytest

from bench.errors import CalibrationError
from bench.fit import (
    Estimate,
    StepMean,
    closed_form_expo,
    fit_motor,
    measured_k1,
    through_origin,
)


def _truth(pwm):
    # Quadratic that flattens towards 2000 us, like the shipped truth.
    return 0.334 + 6.42e-3 * (pwm - 1000) - 3.04e-6 * (pwm - 1000) ** 2


def _sweep(rng, noise=0.005, hyst=0.05, k2=1.5e-5, ratio=0.02, step=50):
    ups = np.arange(1100, 2001, step, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    out = []
    for pwm, d in seq:
        t = _truth(pwm)
        omega = np.sqrt(t / k2)
        out.append(
            StepMean(
                pwm_us=pwm,
                direction=d,
                thrust_n=t * (1 + d * hyst) + noise * rng.standard_normal(),
                thrust_se_n=noise,
                n=100,
                rpm=omega * 60 / (2 * np.pi),
                torque_n_m=ratio * t,
            )
        )
    return out


def test_curved_fit_recovers_the_curve_through_hysteresis_within_half_a_percent():
    fit = fit_motor(1, _sweep(np.random.default_rng(0)))
    lo, hi = fit.usable_range_us
    grid = np.arange(lo, hi + 1, 10.0)
    err = np.abs(fit.thrust_n(grid) / _truth(grid) - 1)
    assert err.max() < 0.005


def _s_curve(pwm):
    # A propeller's throttle curve: convex at the bottom, flattening at the top (the
    # family's shape); a quadratic in PWM misses it by up to 5 % near 1200 us.
    u = (np.asarray(pwm) - 1000.0) / 1000.0
    v = u**1.7
    return 0.1 + 5.0 * 1.3 * v / (1 + 0.3 * v)


def test_curved_fit_follows_an_s_shaped_curve_at_every_step():
    ups = np.arange(1100, 2001, 50, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    steps = [StepMean(p, d, _s_curve(p) * (1 + 0.05 * d), 0.0, 100) for p, d in seq]
    fit = fit_motor(1, steps)
    grid = np.arange(1200, 1901, 50.0)
    np.testing.assert_allclose(fit.thrust_n(grid), _s_curve(grid), rtol=2e-3)


def test_rising_steps_alone_give_the_step_means_with_their_window_errors():
    steps = [StepMean(p, -1, _s_curve(p), 0.01, 100) for p in np.arange(1100, 2001, 100.0)]
    fit = fit_motor(1, steps)
    np.testing.assert_allclose(fit.thrust_n(1500.0), _s_curve(1500.0))
    np.testing.assert_allclose(fit.thrust_se_n(1500.0), 0.01)
    np.testing.assert_allclose(fit.thrust_se_n(1550.0), 0.01 / np.sqrt(2))


def test_confidence_band_covers_the_truth_in_most_seeded_sweeps():
    covered = 0
    for seed in range(40):
        fit = fit_motor(1, _sweep(np.random.default_rng(seed), hyst=0.0))
        t, se = fit.thrust_n(1500.0), fit.thrust_se_n(1500.0)[0]
        covered += abs(t - _truth(1500.0)) <= 1.96 * se
    assert covered >= 34  # 95 % nominal, binomial slack for 40 trials


def test_usable_range_ends_where_the_slope_flattens():
    fit = fit_motor(1, _sweep(np.random.default_rng(1), noise=0.0, hyst=0.0))
    slope = lambda p: 6.42e-3 - 2 * 3.04e-6 * (p - 1000)  # noqa: E731
    expected_hi = 1000 + (6.42e-3 - 0.1 * slope(1100)) / (2 * 3.04e-6)
    assert fit.usable_range_us[0] == 1100
    # The curve is linear between the 50 us steps: the end is found to within a step.
    assert fit.usable_range_us[1] == pytest.approx(expected_hi, abs=50)


def test_straight_line_is_flagged_for_missing_the_curvature():
    fit = fit_motor(1, _sweep(np.random.default_rng(2), noise=0.001))
    assert fit.linear_residuals.structured
    assert not fit.curved_residuals.structured
    assert any("straight line" in w for w in fit.warnings)


def test_k2_and_torque_ratio_through_the_origin():
    fit = fit_motor(1, _sweep(np.random.default_rng(3), k2=1.7e-5, ratio=0.016))
    assert fit.k2_n_s2.value == pytest.approx(1.7e-5, rel=0.01)
    lo, hi = fit.k2_n_s2.ci95
    assert lo < fit.k2_n_s2.value < hi
    assert fit.k2_loglog_slope.value == pytest.approx(2.0, abs=0.05)
    assert not fit.k2_intercept_flag
    assert fit.torque_ratio_m.value == pytest.approx(0.016, rel=0.01)


def test_through_origin_is_the_closed_form():
    x = np.array([1.0, 2.0, 3.0])
    y = np.array([2.1, 3.9, 6.0])
    est = through_origin(x, y)
    assert est.value == pytest.approx(np.sum(x * y) / np.sum(x * x))
    assert est.ci95[0] < est.value < est.ci95[1]


@pytest.mark.parametrize("expo", [-0.6, 0.0, 0.3, 0.65])
def test_closed_form_expo_recovers_the_ardupilot_exponent(expo):
    a = np.linspace(0.05, 0.95, 19)
    y = (1 - expo) * a + expo * a**2
    assert closed_form_expo(a, y) == pytest.approx(expo)


def test_autopilot_parameters_from_a_concave_curve():
    fit = fit_motor(1, _sweep(np.random.default_rng(4), noise=0.0, hyst=0.0))
    assert fit.ardupilot["MOT_SPIN_MIN"] == pytest.approx(0.1)
    assert fit.ardupilot["MOT_SPIN_MAX"] == pytest.approx(fit.usable_range_us[1] / 1000 - 1)
    assert -1 <= fit.ardupilot["MOT_THST_EXPO"] < 0  # concave thrust: negative expo
    assert fit.px4_thr_mdl_fac == 0.0 and fit.px4_thr_mdl_fac_raw < 0
    pwm, thrust = fit.curve_table()
    assert np.all(np.diff(pwm) > 0) and np.all(np.diff(thrust) > 0)
    assert pwm[0] == fit.usable_range_us[0] and pwm[-1] == fit.usable_range_us[1]


def test_too_few_steps_is_a_clear_error():
    with pytest.raises(CalibrationError, match="need at least 4"):
        fit_motor(2, _sweep(np.random.default_rng(5))[:3])


def test_without_rpm_or_torque_there_is_no_k2_and_no_torque_ratio():
    steps = [
        StepMean(s.pwm_us, s.direction, s.thrust_n, s.thrust_se_n, s.n)
        for s in _sweep(np.random.default_rng(6))
    ]
    fit = fit_motor(1, steps)
    assert fit.k2_n_s2 is None and fit.torque_ratio_m is None
    assert fit.usable_range_us[0] == 1100


def test_smoothing_the_levels_halves_the_noise_of_the_step_means():
    ups = np.arange(1100, 2001, 50, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    fit_err, raw_err = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        steps = [StepMean(p, d, _s_curve(p) + 0.01 * rng.standard_normal(), 0.01, 100)
                 for p, d in seq]  # fmt: skip
        fit = fit_motor(1, steps)
        raw = {p: np.mean([s.thrust_n for s in steps if s.pwm_us == p]) for p in ups}
        grid = ups[(ups >= 1200) & (ups <= 1850)]  # both branches measured
        fit_err.append(fit.thrust_n(grid) - _s_curve(grid))
        raw_err.append(np.array([raw[p] for p in grid]) - _s_curve(grid))
    assert np.sqrt(np.mean(np.square(fit_err))) < 0.7 * np.sqrt(np.mean(np.square(raw_err)))


def _est(value, se):
    return Estimate(value, se, (value - 2 * se, value + 2 * se))


def test_measured_k1_is_the_product_of_the_means_with_their_errors_and_scatter():
    # one motor's ratio 0.4 % off: the scatter of the per-motor k1 dominates the fits' SEs
    ratio = [_est(0.02, 1e-6), _est(0.02, 1e-6), _est(0.02, 1e-6), _est(0.02008, 1e-6)]
    k2 = [_est(1.5e-5, 1e-10)] * 4
    k1, std_pct = measured_k1(ratio, k2)
    assert k1 == pytest.approx(0.02002 * 1.5e-5)
    per_motor = np.array([0.02, 0.02, 0.02, 0.02008]) * 1.5e-5
    scatter_pct = 100 * per_motor.std(ddof=1) / 2 / k1
    assert scatter_pct < std_pct < 1.01 * scatter_pct
    # equal motors: only the fits' standard errors of the means are left
    _, std_pct = measured_k1([_est(0.02, 2e-5)] * 4, [_est(1.5e-5, 0.0)] * 4)
    assert std_pct == pytest.approx(100 * (2e-5 / 2) / 0.02)


def test_known_window_noise_keeps_the_curve_from_following_it():
    # The slope between steps is what a flight feels; a table that follows the steps' noise
    # has a kink at every step. With the windows' variance known the smoothing keeps less.
    ups = np.arange(1100, 2001, 50, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    grid = ups[(ups >= 1200) & (ups <= 1850)]
    kinks: dict[bool, list[np.ndarray]] = {True: [], False: []}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        values = [(p, d, _s_curve(p) + 0.01 * rng.standard_normal()) for p, d in seq]
        for known in (True, False):
            # a window SE of 0 is an unknown one: the smoothing falls back to GCV
            steps = [StepMean(p, d, t, 0.01 if known else 0.0, 100) for p, d, t in values]
            fit = fit_motor(1, steps)
            kinks[known].append(np.diff(fit.thrust_n(grid) - _s_curve(grid), n=2))
    rms = {k: np.sqrt(np.mean(np.square(v))) for k, v in kinks.items()}
    assert rms[True] < 0.8 * rms[False]


def test_one_step_far_off_its_window_noise_does_not_bend_the_curve():
    ups = np.arange(1100, 2001, 50, dtype=float)
    seq = [(p, -1) for p in ups] + [(p, 1) for p in ups[-2::-1]]
    se = 0.005
    rng = np.random.default_rng(4)
    steps = [StepMean(p, d, _s_curve(p) + se * rng.standard_normal(), se, 100) for p, d in seq]
    clean = fit_motor(1, steps)
    # the rising step at 1500 us read 8 window deviations high (a disturbed window)
    bad = [replace(s, thrust_n=s.thrust_n + 8 * se) if (s.pwm_us, s.direction) == (1500, -1)
           else s for s in steps]  # fmt: skip
    fit = fit_motor(1, bad)
    # without the down-weighting the level moves by 3.6 se (0.5 se with it)
    assert abs(fit.thrust_n(1500.0) - clean.thrust_n(1500.0)) < 1.5 * se

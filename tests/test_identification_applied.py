"""The period's applied wrench: the lag model's closed form against the lag integrated
numerically, the speed limits, and the commanded wrench without a lag model."""

import math

import numpy as np
import pytest

from companion.identification.applied import AppliedWrench
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
LAG_S = 0.02
DT_S = 0.004


def _integrated(omega0, command, dt_s, lag_s, steps=20000):
    """The period's mean of omega^2 and omega along w' = (w_cmd - w) / lag, numerically."""
    t = (np.arange(steps) + 0.5) * dt_s / steps
    w = command + (omega0 - command) * np.exp(-t[:, None] / lag_s)
    return (w * w).mean(axis=0), w.mean(axis=0)


def test_the_period_means_follow_the_first_order_lag():
    applied = AppliedWrench(NOMINAL, LAG_S)
    start = [300.0, 310.0, 320.0, 330.0]
    command = np.array([350.0, 340.0, 300.0, 360.0])
    applied.period(0.0, start, (0.0, 0.0, 0.0), 0.0)  # the rotors taken at the first command
    u0, u1, u2, u3, hz, h_start, *mean_sq = applied.period(DT_S, command.tolist(), (), 0.0)
    want_sq, want_w = _integrated(np.array(start), command, DT_S, LAG_S)
    assert mean_sq == pytest.approx(want_sq, rel=1e-7)
    alloc = np.array(applied.allocation_flat[:12]).reshape(3, 4)
    assert (u1, u2, u3) == pytest.approx(alloc @ want_sq, rel=1e-7, abs=1e-12)
    assert u0 == pytest.approx(NOMINAL.k2_n_s2 * want_sq.sum(), rel=1e-7)
    spin = np.array(NOMINAL.spin_signs, dtype=float)
    assert hz == pytest.approx(NOMINAL.motor_inertia_kg_m2 * spin @ want_w, rel=1e-7)
    assert h_start == pytest.approx(NOMINAL.motor_inertia_kg_m2 * spin @ start, rel=1e-12)


def test_commands_beyond_the_motors_reach_give_no_more_than_its_ends():
    applied = AppliedWrench(NOMINAL, 0.0)
    *_, m0, m1, m2, m3 = applied.period(DT_S, [0.0, 1e4, 1e4, 0.0], (0.0, 0.0, 0.0), 0.0)
    w_lo, w_hi = NOMINAL.omega_min_rad_s, NOMINAL.omega_max_rad_s
    top = [math.sqrt(m.curve.thrust_n[-1] / NOMINAL.k2_n_s2) for m in NOMINAL.motors]
    assert math.sqrt(m0) >= w_lo and math.sqrt(m3) >= w_lo
    assert math.sqrt(m1) == pytest.approx(min(top[1], w_hi))
    assert math.sqrt(m2) == pytest.approx(min(top[2], w_hi))


def test_without_a_lag_model_the_commanded_wrench_is_taken_as_applied():
    applied = AppliedWrench(NOMINAL, 0.0)
    out = applied.period(DT_S, [300.0] * 4, np.array([0.01, -0.02, 0.003]), 6.5)
    assert out[:4] == (6.5, 0.01, -0.02, 0.003)

"""The regression filter H(s) = wf^2 / (s + wf)^2: its step at any period, restarting some
channels from rest."""

import numpy as np
import pytest

from companion.identification import RegressionFilter


def test_restarted_channels_follow_a_switched_on_signal_and_the_others_keep_their_state():
    dt_s = 0.004
    ran, fresh = RegressionFilter(3, 2.0), RegressionFilter(3, 2.0)
    ran.start_at_rest()
    for _ in range(50):
        ran.advance_floats(dt_s, [1.0, 2.0, 3.0])
    kept = ran.y[0]
    ran.restart_at_rest(slice(1, 3))
    fresh.start_at_rest()
    for _ in range(20):
        y, _ = ran.advance_floats(dt_s, [1.0, 5.0, -1.0])
        expected, _ = fresh.advance_floats(dt_s, [0.0, 5.0, -1.0])
    # the restarted channels as if the signal had been switched on at the restart
    assert y[1:] == pytest.approx(expected[1:], rel=1e-12)
    # the first channel went on from where it was (a constant input: it keeps rising to 1)
    assert kept < y[0] < 1.0 and not np.isclose(y[0], expected[0])


@pytest.mark.parametrize("dt_s", [1e-4, 0.004, 0.008, 0.02, 0.5])
@pytest.mark.parametrize("corner_hz", [0.5, 2.0, 20.0])
def test_a_step_from_rest_follows_the_filters_step_response_at_any_period(dt_s, corner_hz):
    f = RegressionFilter(1, corner_hz)
    f.start_at_rest()
    wf = 2.0 * np.pi * corner_hz
    for k in range(1, 6):
        (y,), (dy,) = f.advance_floats(dt_s, [1.0])
        t = k * dt_s
        # H(s) / s = wf^2 / (s (s + wf)^2): y = 1 - e^-wt (1 + wt), dy = wf^2 t e^-wt
        assert y == pytest.approx(1.0 - np.exp(-wf * t) * (1.0 + wf * t), rel=1e-9, abs=1e-15)
        assert dy == pytest.approx(wf * wf * t * np.exp(-wf * t), rel=1e-9, abs=1e-15)


def test_a_period_of_twice_the_length_is_two_periods_of_the_same_input():
    once, twice = RegressionFilter(2, 2.0), RegressionFilter(2, 2.0)
    for f in (once, twice):
        f.start_at_rest()
        f.advance_floats(0.004, [1.0, -2.0])
    y_once = once.advance_floats(0.008, [3.0, 0.5])
    twice.advance_floats(0.004, [3.0, 0.5])
    y_twice = twice.advance_floats(0.004, [3.0, 0.5])
    assert y_once[0] == pytest.approx(y_twice[0], rel=1e-12)
    assert y_once[1] == pytest.approx(y_twice[1], rel=1e-12)

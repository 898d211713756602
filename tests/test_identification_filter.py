"""The regression filter H(s) = wf^2 / (s + wf)^2: restarting some channels from rest."""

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

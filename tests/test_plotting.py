"""Log axes a reader can read."""

import numpy as np

from companion.plotting import LOG_FLOOR_DECADES, log_limits, positive_or_nan


def test_a_log_axis_ignores_zeros_and_round_off_but_keeps_every_real_decade():
    values = np.array([0.0, 1e-300, 2e-4, 3.0, np.nan])
    assert np.isnan(positive_or_nan(values)[[0, 4]]).all()
    lo, hi = log_limits([values, np.array([-1.0, 40.0])])
    assert hi == 100.0
    assert lo >= 40.0 * 10.0**-LOG_FLOOR_DECADES / 10.0  # the 1e-300 offset cannot drag it
    assert lo <= 2e-4  # the smallest real value stays on the axis
    assert log_limits([np.zeros(3)]) is None

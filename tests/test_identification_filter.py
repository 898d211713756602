"""The regression filter H(s) = wf^2 / (s + wf)^2: its outputs and a restart of some channels."""

import math

import numpy as np
import pytest

from companion.identification import IdentificationError, RegressionFilter

DT_S = 0.004


def _ramp_filter(n_steps: int) -> RegressionFilter:
    """Three channels, each a ramp of its own slope (1, 2, 3 per s), from rest."""
    f = RegressionFilter(3, 2.0)
    f.start_at_rest()
    for k in range(n_steps):
        f.advance_floats(DT_S, [(k + 1) * DT_S * s for s in (1.0, 2.0, 3.0)])
    return f


def test_filtered_derivative_of_a_ramp_is_its_slope():
    f = _ramp_filter(1000)  # 4 s: 50 time constants
    # to the ripple a held (staircase) ramp leaves at the sample instants, (wf dt)^2 / 12
    assert np.allclose(f.dy, [1.0, 2.0, 3.0], rtol=5e-4)


def test_restarting_some_channels_leaves_the_others_as_they_were():
    f, untouched = _ramp_filter(100), _ramp_filter(100)
    f.start_at_rest([0, 2])
    fresh = RegressionFilter(3, 2.0)
    fresh.start_at_rest()
    for k in range(100, 150):
        u = [(k + 1) * DT_S * s for s in (1.0, 2.0, 3.0)]
        f.advance_floats(DT_S, u)
        untouched.advance_floats(DT_S, u)
        fresh.advance_floats(DT_S, u)
    assert f.y[1] == untouched.y[1] and f.dy[1] == untouched.dy[1]
    # the restarted channels forgot their history: a filter started at rest with the same
    # samples from the restart on
    assert f.y[[0, 2]] == pytest.approx(fresh.y[[0, 2]], rel=1e-12)
    assert f.dy[[0, 2]] == pytest.approx(fresh.dy[[0, 2]], rel=1e-12)
    assert not math.isclose(f.y[0], untouched.y[0], rel_tol=1e-3)


def test_a_sample_of_the_wrong_size_is_refused():
    with pytest.raises(IdentificationError, match="3 channels"):
        RegressionFilter(3, 2.0).step(DT_S, np.zeros(4))

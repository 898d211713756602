"""The inter-sample fit: rotor speeds as a linear function of the rate loop's inputs."""

import math

import numpy as np
import pytest

from companion.inter_sample_fit import (
    FIT_MIN_REPORTS_PER_INPUT,
    RATE_DOT_TERMS,
    RATE_LOOP_INPUTS,
    InterSampleFit,
    rate_loop_inputs,
)
from companion.motor_output_model import MotorOutputError


def test_rate_loop_inputs_are_the_attitude_error_the_targets_the_rates_and_the_thrust():
    roll = 0.02  # the target rolled 0.02 rad from level, the vehicle level
    target = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    dots = [(1.0, 2.0, 3.0)] + [(0.0, 0.0, 0.0)] * (RATE_DOT_TERMS - 1)
    x = rate_loop_inputs((0.0, 0.0, 0.3), (0.1, 0.2, 0.3), dots, target, (0.4, 0.5, 0.6), 12.0)
    assert len(x) == RATE_LOOP_INPUTS
    # the yaw of the vehicle is 0.3 rad off the target's: the error shows it, and the roll
    assert x[0] == pytest.approx(roll, abs=1e-3) and x[2] == pytest.approx(-0.3, abs=1e-2)
    assert x[3:12] == pytest.approx([0.4, 0.5, 0.6, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    assert x[12:-1] == [0.0] * (3 * RATE_DOT_TERMS - 3) and x[-1] == 12.0


def test_the_inter_sample_fit_waits_for_enough_reports_and_rejects_bad_settings():
    fit = InterSampleFit(2)
    for k in range(2 * FIT_MIN_REPORTS_PER_INPUT + 2):  # two reports before a difference
        assert fit.gain() is None
        fit.add(0.02 * k, [math.sin(k), math.cos(3 * k)], [600.0 + math.sin(k)] * 4)
    assert fit.gain() is not None and fit.gain().shape == (2, 4)
    fit.add(1.0, [math.nan, 0.0], [600.0] * 4)  # a bad input is skipped
    with pytest.raises(MotorOutputError):
        InterSampleFit(0)
    with pytest.raises(MotorOutputError):
        InterSampleFit(3, memory_s=0.0)


def test_the_inter_sample_fit_stays_bounded_along_inputs_its_reports_barely_moved_apart():
    """Two inputs that moved together in every report but for a trace (as exact sensors'
    rate quotients do) leave their difference all but unseen: the fit does not read the
    speeds' noise as a gain along it (which a later step in that direction, a take-off's
    setpoint step, would turn into a large correction)."""
    rng = np.random.default_rng(5)
    fit = InterSampleFit(2)
    for k in range(200):
        u = float(rng.standard_normal())
        x = [u, u + 1e-3 * rng.standard_normal()]
        # omega^2 = 360^2 + 100 u (+ noise): the gain is 100 along the inputs' common direction
        w2 = 360.0**2 + 100.0 * u + rng.standard_normal()
        fit.add(0.02 * k, x, [math.sqrt(w2)] * 4)
    gain = fit.gain()
    assert gain is not None
    assert gain[0] + gain[1] == pytest.approx([100.0] * 4, rel=0.01)
    # along the difference the data say next to nothing: no gain of the noise's making
    assert np.all(np.abs(gain[1] - gain[0]) < 10.0)

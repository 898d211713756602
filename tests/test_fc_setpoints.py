"""sitl.fc.setpoints: offboard setpoints checked as PX4 takes them and turned into NWU/FLU."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion import frames
from sitl.fc import Reply, Result
from sitl.fc.setpoints import (
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_THRUST_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
    parse_attitude_setpoint,
    parse_motor_setpoint,
)

LEVEL = (1.0, 0.0, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
        lambda q: sum(v * v for v in q) > 0.1
    )
)
def test_an_attitude_setpoint_is_the_unit_quaternion_in_nwu_flu(q):
    unit = np.array(q) / np.linalg.norm(q)
    sp = parse_attitude_setpoint(unit.tolist(), (0.1, -0.2, 0.3), 0.5, 0)
    assert not isinstance(sp, Reply)
    assert np.allclose(sp.q_nwu_flu, frames.quat_ned_frd_to_nwu_flu(unit), atol=1e-12)
    assert sp.rate_flu_rad_s == tuple(frames.frd_to_flu(np.array([0.1, -0.2, 0.3])).tolist())
    assert sp.rate_given == (True, True, True) and sp.thrust == 0.5


def test_ignored_fields_are_not_checked_and_not_kept():
    sp = parse_attitude_setpoint(
        (math.nan,) * 4,
        (0.5, 0.5, math.nan),
        math.nan,
        TYPEMASK_ATTITUDE_IGNORE | TYPEMASK_THRUST_IGNORE | TYPEMASK_YAW_RATE_IGNORE,
    )
    assert not isinstance(sp, Reply)
    assert sp.q_nwu_flu is None and sp.thrust is None and sp.rate_given == (True, True, False)
    assert sp.rate_flu_rad_s[2] == 0.0


@pytest.mark.parametrize(
    ("q", "rates", "thrust", "mask", "why"),
    [
        (LEVEL, (0.0, 0.0, 0.0), 0.5, TYPEMASK_ATTITUDE_IGNORE | 3, "ignores the attitude"),
        ((1.2, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0, "quaternion norm"),
        ((math.inf, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0, "attitude not finite"),
        (LEVEL, (25.0, 0.0, 0.0), 0.5, 0, "body rate"),
        (LEVEL, (0.0, 0.0, 0.0), 1.5, 0, "thrust"),
    ],
)
def test_unusable_attitude_setpoints_are_refused_with_the_reason(q, rates, thrust, mask, why):
    reply = parse_attitude_setpoint(q, rates, thrust, mask)
    assert isinstance(reply, Reply) and reply.result == Result.DENIED and why in reply.reason


def test_motor_commands_are_clipped_within_the_tolerance_and_refused_beyond():
    assert parse_motor_setpoint([1.00005, -0.00005, 0.5, 0.25, 9.0]) == [1.0, 0.0, 0.5, 0.25]
    for bad in ([0.5, 0.5, 0.5], [0.5, math.nan, 0.5, 0.5], [0.5, 0.5, 1.1, 0.5]):
        reply = parse_motor_setpoint(bad)
        assert isinstance(reply, Reply) and reply.result == Result.DENIED

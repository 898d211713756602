"""sitl.fc.position: the cascaded position loop's thrust vector and its limits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.fc.position import (
    THRUST_MAX_NORM,
    THRUST_MIN_NORM,
    TILT_MAX_RAD,
    PositionController,
)

G = 9.81
HOVER = 0.4
metres = st.floats(-20.0, 20.0)
speeds = st.floats(-5.0, 5.0)


def test_at_the_target_and_still_it_asks_hover_thrust_straight_up():
    loop = PositionController(G)
    tx, ty, tz, norm = loop.thrust_vector(
        0.004, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0], None, HOVER
    )
    assert (tx, ty) == (0.0, 0.0)
    assert tz == pytest.approx(HOVER, rel=1e-12) and norm == tz


def test_below_the_target_it_climbs_and_landing_descends_whatever_the_target():
    climb = PositionController(G).thrust_vector(0.004, [0, 0, 0], [0, 0, 0], [0, 0, 2], None, HOVER)
    land = PositionController(G).thrust_vector(0.004, [0, 0, 2], [0, 0, 0], [0, 0, 2], 0.7, HOVER)
    assert climb[2] > HOVER > land[2]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(metres, min_size=3, max_size=3),
    st.lists(speeds, min_size=3, max_size=3),
    st.lists(metres, min_size=3, max_size=3),
    st.one_of(st.none(), st.floats(0.1, 3.0)),
)
def test_the_thrust_vector_respects_tilt_and_magnitude_limits(pos, vel, target, descent):
    loop = PositionController(G)
    for _ in range(5):
        tx, ty, tz, norm = loop.thrust_vector(0.004, pos, vel, target, descent, HOVER)
    assert THRUST_MIN_NORM - 1e-12 <= tz <= THRUST_MAX_NORM + 1e-12
    assert math.hypot(tx, ty) <= tz * math.tan(TILT_MAX_RAD) + 1e-9
    assert norm == pytest.approx(math.sqrt(tx * tx + ty * ty + tz * tz))
    assert norm <= THRUST_MAX_NORM + 1e-9

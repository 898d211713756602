"""sitl.fc.mixer: torque and thrust to motor commands through the vehicle file's curves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.vehicle import default_truth_path, load_vehicle
from sitl.fc import Allocator

VEHICLE = load_vehicle(default_truth_path())


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-0.05, 0.05),
    st.floats(0.0, 20.0),
)
def test_allocation_stays_within_motor_limits_and_is_exact_when_feasible(u1, u2, u3, thrust):
    alloc = Allocator(VEHICLE)
    f = np.array(alloc.motor_thrusts_n((u1, u2, u3), thrust))
    lo, hi = np.array(alloc.thrust_min_n), np.array(alloc.thrust_max_n)
    assert np.all(f >= lo - 1e-9) and np.all(f <= hi + 1e-9)
    exact = np.linalg.solve(alloc.b, [u1, u2, u3, thrust])
    if np.all(exact >= lo) and np.all(exact <= hi):
        assert np.allclose(f, exact, atol=1e-9)


def test_allocation_commands_reproduce_the_thrust_through_each_curve():
    alloc = Allocator(VEHICLE)
    thrust = [1.2, 2.0, 1.7, 2.5]
    cmd = alloc.commands_for_thrusts(thrust)
    assert alloc.thrusts_for_commands(cmd) == pytest.approx(thrust, rel=1e-9)

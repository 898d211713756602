import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import (
    MotorCommandMap,
    max_collective_thrust_n,
    normalized_motor_commands,
    normalized_thrust,
)
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 12.0), min_size=4, max_size=4))
def test_motor_command_map_is_the_thrust_curves_inverse(thrusts_n):
    expected = normalized_motor_commands(NOMINAL, np.array(thrusts_n))
    np.testing.assert_allclose(MotorCommandMap(NOMINAL).commands(thrusts_n), expected, atol=1e-12)


def test_normalized_thrust_is_the_fraction_of_full_collective_thrust():
    full = max_collective_thrust_n(NOMINAL)
    assert normalized_thrust(NOMINAL, full / 2) == 0.5
    assert normalized_thrust(NOMINAL, 2 * full) == 1.0
    assert normalized_thrust(NOMINAL, -1.0) == 0.0

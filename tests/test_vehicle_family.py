"""The shipped vehicle family: names, paths, hover within the motor limits."""

import numpy as np
import pytest

from companion.vehicle import (
    FAMILY,
    VehicleFileError,
    default_nominal_path,
    default_truth_path,
    family_paths,
    load_vehicle,
)
from sitl.plant import Plant


def test_family_lists_the_paper_first_and_its_paths_are_the_defaults():
    assert FAMILY[0] == "paper"
    assert family_paths("paper") == (default_truth_path(), default_nominal_path())


def test_unknown_family_member_is_a_clear_error():
    with pytest.raises(VehicleFileError, match="racer5"):
        family_paths("nope")


@pytest.mark.parametrize("name", FAMILY)
def test_family_member_hovers_within_its_motor_limits_with_margin(name):
    plant = Plant(load_vehicle(family_paths(name)[0]))
    omega = plant.hover_omega_rad_s()
    v = plant.vehicle
    span = v.omega_max_rad_s - v.omega_min_rad_s
    assert np.all(omega >= v.omega_min_rad_s + 0.2 * span)
    assert np.all(omega <= v.omega_max_rad_s - 0.2 * span)

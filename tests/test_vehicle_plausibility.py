"""Plausibility warnings for numbers no propeller multirotor has."""

import tomllib
import warnings
from dataclasses import replace

import numpy as np
import pytest

from companion.vehicle import (
    FAMILY,
    VehiclePlausibilityWarning,
    default_truth_path,
    family_paths,
    load_vehicle,
    plausibility_findings,
    vehicle_from_dict,
    vehicle_to_toml,
)
from sitl.plant import Plant

REAL_MEMBERS = [name for name in FAMILY if name != "paper"]


@pytest.mark.parametrize("name", REAL_MEMBERS)
def test_family_member_is_a_plausible_propeller_vehicle(name):
    truth_path, nominal_path = family_paths(name)
    truth, nominal = load_vehicle(truth_path), load_vehicle(nominal_path)
    assert 0.3 <= truth.mass_kg <= 3.0
    assert 0.01 <= truth.k1_n_m_s2 / truth.k2_n_s2 <= 0.03
    assert 5e-6 <= truth.motor_inertia_kg_m2 <= 2e-4
    assert 0.015 <= truth.time_constant_s <= 0.06
    # the centre of mass within 3 cm of the frame centre (the motors' mean position)
    assert np.linalg.norm(truth.motor_positions_flu_m.mean(axis=0)) <= 0.03
    off_diagonal = truth.inertia_kg_m2[np.triu_indices(3, k=1)]
    assert np.all(off_diagonal != 0)
    tops = np.array([m.curve.thrust_n[-1] for m in truth.motors])
    assert 0.02 <= np.max(np.abs(tops / tops.mean() - 1)) <= 0.04
    weight_n = truth.mass_kg * truth.gravity_m_s2
    assert 2.0 <= tops.sum() / weight_n <= 5.0
    # the belief: the truth's geometry, rotors, curves, mass and inertia
    assert vehicle_to_toml(replace(nominal, name=truth.name)) == vehicle_to_toml(truth)


@pytest.mark.parametrize("name", REAL_MEMBERS)
def test_family_member_hovers_at_40_to_60_percent_throttle(name):
    command = Plant(load_vehicle(family_paths(name)[0])).hover_command()
    assert np.all((command >= 0.38) & (command <= 0.62))


def test_paper_vehicle_warns_that_its_rotors_are_no_propellers():
    with pytest.warns(VehiclePlausibilityWarning) as record:
        load_vehicle(default_truth_path())
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert messages[0].startswith("paper_truth.toml: yaw ratio k1/k2 = 5 m")
    assert "rotor inertia 0.001 kg m^2" in messages[1]


@pytest.mark.parametrize("name", REAL_MEMBERS)
def test_family_member_loads_without_plausibility_warnings(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error", VehiclePlausibilityWarning)
        for path in family_paths(name):
            load_vehicle(path)


def _family_dict(name="x450"):
    return tomllib.loads(family_paths(name)[0].read_text())


def test_weak_motors_are_implausible():
    data = _family_dict()
    data["body"]["mass_kg"] = 2.9  # hover within 10 % of omega_max
    findings = plausibility_findings(vehicle_from_dict(data))
    assert any(f.startswith("thrust-to-weight 1.27") for f in findings)
    assert any(f.startswith("hover rotor speeds") for f in findings)


def test_overpowered_motors_are_implausible():
    data = _family_dict()
    data["body"]["mass_kg"] = 0.25
    findings = plausibility_findings(vehicle_from_dict(data))
    assert any(f.startswith("thrust-to-weight 14.7") for f in findings)
    assert any(f.startswith("hover rotor speeds") for f in findings)


def test_a_weak_yaw_ratio_is_implausible():
    data = _family_dict()
    data["rotors"]["k1_n_m_s2"] = data["rotors"]["k2_n_s2"] * 0.004
    (finding,) = plausibility_findings(vehicle_from_dict(data))
    assert finding.startswith("yaw ratio k1/k2 = 0.004 m")

import os
import tomllib
import warnings
from dataclasses import replace

import numpy as np
import pytest

from companion.vehicle import (
    FAMILY,
    MAX_FILE_BYTES,
    VehicleFileError,
    VehiclePlausibilityWarning,
    default_nominal_path,
    default_truth_path,
    family_paths,
    load_vehicle,
    plausibility_findings,
    save_vehicle,
    vehicle_from_dict,
    vehicle_to_toml,
)
from sitl.plant import Plant


def _truth_dict():
    return tomllib.loads(default_truth_path().read_text())


def test_shipped_vehicles_load_with_paper_numbers():
    for path in (default_truth_path(), default_nominal_path()):
        v = load_vehicle(path)
        assert v.mass_kg == 0.7
        assert v.inertia_kg_m2[0, 1] == -0.0012
        assert v.k2_n_s2 == 1.485e-5
        assert [m.spin for m in v.motors] == ["ccw", "ccw", "cw", "cw"]


def test_default_curve_gives_hover_near_340_rad_s():
    v = load_vehicle(default_truth_path())
    hover_thrust_n = v.mass_kg * v.gravity_m_s2 / 4
    assert np.sqrt(hover_thrust_n / v.k2_n_s2) == pytest.approx(340, abs=5)
    pwm = v.motors[0].curve.pwm_for_thrust_us(hover_thrust_n)
    assert v.motors[0].curve.thrust_at_pwm_n(pwm) == pytest.approx(hover_thrust_n)


def test_save_and_load_round_trip(tmp_path):
    v = load_vehicle(default_truth_path())
    out = tmp_path / "v.toml"
    save_vehicle(v.with_param_error(0.3), out)
    w = load_vehicle(out)
    assert w.mass_kg == pytest.approx(0.91)
    assert np.allclose(w.inertia_kg_m2, v.inertia_kg_m2 * 1.3)
    assert np.allclose(w.motors[2].curve.thrust_n, v.motors[2].curve.thrust_n)


@pytest.mark.parametrize(
    ("mutate", "entry"),
    [
        (lambda d: d["body"].update(mass_kg=-1.0), "body.mass_kg"),
        (lambda d: d["body"].pop("mass_kg"), "body.mass_kg"),
        (lambda d: d["body"].update(mass_kg=float("nan")), "body.mass_kg"),
        (
            lambda d: d["body"].update(inertia_kg_m2=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
            "body.inertia_kg_m2",
        ),
        (
            lambda d: d["body"].update(inertia_kg_m2=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
            "body.inertia_kg_m2",
        ),
        (lambda d: d["rotors"].update(omega_max_rad_s=100.0), "rotors.omega_max_rad_s"),
        (lambda d: d["motor"][1].update(spin="up"), "motor[2].spin"),
        (
            lambda d: d["motor"][0].update(thrust_curve_n=[1.0, 0.5] + [2.0] * 19),
            "motor[1].thrust_curve_n",
        ),
        (lambda d: d["motor"].pop(), "motor"),
        (lambda d: d.update(schema_version=99), "schema_version"),
    ],
)
def test_bad_entry_is_named(mutate, entry):
    data = _truth_dict()
    mutate(data)
    with pytest.raises(VehicleFileError) as err:
        vehicle_from_dict(data, "x.toml")
    assert err.value.entry == entry
    assert entry in str(err.value)


def test_broken_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("schema_version = 1\n[body\n")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(bad)
    with pytest.raises(VehicleFileError, match="cannot read"):
        load_vehicle(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda d: d["body"].update(mass_kg=100.0), "cannot hover"),
        (lambda d: d["body"].update(mass_kg=1e300), "0.001..1000 kg"),
        (
            lambda d: d["body"].update(inertia_kg_m2=[[1e6, 0, 0], [0, 1e6, 0], [0, 0, 1e6]]),
            "principal moments",
        ),
    ],
)
def test_a_body_no_multirotor_has_is_refused_saying_why(mutate, words):
    data = _truth_dict()
    mutate(data)
    with pytest.raises(VehicleFileError, match=words):
        vehicle_from_dict(data, "x.toml")


def test_a_file_that_is_no_vehicle_file_is_refused_before_it_is_parsed(tmp_path):
    cases = {
        "/dev/zero": "not a regular file",
        str(tmp_path): "not a regular file",
    }
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    cases[str(big)] = "larger than"
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    cases[str(latin)] = "not UTF-8 text"
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000)
    cases[str(deep)] = "nested too deeply"
    nested = tmp_path / "nested.toml"
    nested.write_text("a = " + "[" * 12 + "]" * 12)
    cases[str(nested)] = "nested deeper than"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    cases[str(fifo)] = "not a regular file"
    for path, words in cases.items():
        with pytest.raises(VehicleFileError, match=words) as err:
            load_vehicle(path)
        assert str(err.value).startswith(path) and "\n" not in str(err.value)


REAL_MEMBERS = [name for name in FAMILY if name != "paper"]


def test_family_lists_the_paper_first_and_its_paths_are_the_defaults():
    assert FAMILY[0] == "paper"
    assert family_paths("paper") == (default_truth_path(), default_nominal_path())


def test_unknown_family_member_is_a_clear_error():
    with pytest.raises(VehicleFileError, match="racer5"):
        family_paths("nope")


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


@pytest.mark.parametrize("name", FAMILY)
def test_family_member_hovers_within_its_motor_limits_with_margin(name):
    plant = Plant(load_vehicle(family_paths(name)[0]))
    omega = plant.hover_omega_rad_s()
    v = plant.vehicle
    span = v.omega_max_rad_s - v.omega_min_rad_s
    assert np.all(omega >= v.omega_min_rad_s + 0.2 * span)
    assert np.all(omega <= v.omega_max_rad_s - 0.2 * span)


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


@pytest.mark.parametrize(
    ("section", "key", "named", "suggestion"),
    [
        ("[body]", "mass_g = 700", "body.mass_g", "did you mean body.mass_kg?"),
        ("[rotors]", "k2_n_s = 1e-5", "rotors.k2_n_s", "did you mean rotors.k2_n_s2?"),
        ("", "schema = 1", "schema", "did you mean schema_version?"),
        ("[body]", "colour = 'red'", "body.colour", "known: mass_kg"),
    ],
)
def test_an_unknown_key_is_an_error_naming_it_with_the_nearest_known_key(
    tmp_path, section, key, named, suggestion
):
    from companion.vehicle import VehicleFileError, default_truth_path, load_vehicle

    text = default_truth_path().read_text(encoding="utf-8")
    # a top-level key goes first; a table's key right under its header
    text = text.replace(f"{section}\n", f"{section}\n{key}\n", 1) if section else f"{key}\n{text}"
    path = tmp_path / "v.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(VehicleFileError) as err:
        load_vehicle(path)
    assert named in str(err.value) and suggestion in str(err.value)


def test_an_unknown_motor_key_is_named_with_its_motor(tmp_path):
    from companion.vehicle import VehicleFileError, default_truth_path, load_vehicle

    text = default_truth_path().read_text(encoding="utf-8")
    text = text.replace("spin =", "spinn = 'cw'\nspin =", 1)
    path = tmp_path / "v.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(VehicleFileError, match=r"motor\[\d\]\.spinn: unknown key; did you mean"):
        load_vehicle(path)


def test_param_error_targets_one_parameter():
    nominal = load_vehicle(default_nominal_path())
    v = nominal.with_param_error(0.2, "Ix")
    assert v.inertia_kg_m2[0, 0] == pytest.approx(1.2 * nominal.inertia_kg_m2[0, 0])
    assert v.mass_kg == nominal.mass_kg and v.inertia_kg_m2[2, 2] == nominal.inertia_kg_m2[2, 2]
    products = nominal.with_param_error(-0.5, "products").inertia_kg_m2
    assert products[0, 1] == pytest.approx(0.5 * nominal.inertia_kg_m2[0, 1])
    assert products[1, 1] == nominal.inertia_kg_m2[1, 1]
    with pytest.raises(VehicleFileError, match="param_error_target"):
        nominal.with_param_error(0.1, "Ixx")

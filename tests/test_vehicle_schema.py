"""The vehicle file's schema: reading, validating, writing, clear errors."""

import os
import tomllib

import numpy as np
import pytest

from companion.vehicle import (
    MAX_FILE_BYTES,
    VehicleFileError,
    default_nominal_path,
    default_truth_path,
    load_vehicle,
    save_vehicle,
    vehicle_from_dict,
)


def _truth_dict():
    return tomllib.loads(default_truth_path().read_text())


def test_shipped_vehicles_load_with_paper_numbers():
    for path in (default_truth_path(), default_nominal_path()):
        v = load_vehicle(path)
        assert v.mass_kg == 0.7
        assert v.inertia_kg_m2[0, 1] == -0.0012
        assert v.k2_n_s2 == 1.485e-5
        assert [m.spin for m in v.motors] == ["ccw", "ccw", "cw", "cw"]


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


def test_a_measured_k1_std_round_trips_and_is_absent_by_default(tmp_path):
    from dataclasses import replace

    v = load_vehicle(default_nominal_path())
    assert v.k1_std_pct is None
    save_vehicle(v, tmp_path / "plain.toml")
    assert "k1_std_pct" not in (tmp_path / "plain.toml").read_text()
    save_vehicle(replace(v, k1_std_pct=0.04), tmp_path / "v.toml")
    assert load_vehicle(tmp_path / "v.toml").k1_std_pct == 0.04


@pytest.mark.parametrize("value", [-0.1, 0.0, 150.0, "1 %"])
def test_a_k1_std_that_is_no_percentage_is_named(value):
    data = _truth_dict()
    data["rotors"]["k1_std_pct"] = value
    with pytest.raises(VehicleFileError) as err:
        vehicle_from_dict(data)
    assert "rotors.k1_std_pct" in str(err.value)

"""`companion fly --apply-rate-params` and `--write-rate-params` (companion.rate_params_cli)
as a real subprocess against the scripted vehicle; the flight that proposes gains scaled to an
identified inertia against the SITL is in tests/test_companion_fly_cli.py."""

import json
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import FAKE_CONTROLLER, SHORT_FLIGHT, FakeVehicle, fly_subprocess

from companion.rate_params import PX4_DEFAULT_GAINS


@pytest.mark.slow
def test_rate_gains_are_set_on_the_vehicle_when_asked_after_disarming():
    # the motor path: the law identifies the inertia from its own commands
    with FakeVehicle() as fake:
        proc = fly_subprocess(
            "--connect", fake.url, "--controller", FAKE_CONTROLLER, "--output", "motors",
            "--json", *SHORT_FLIGHT, "--apply-rate-params",
        )  # fmt: skip
        out, err = proc.communicate(timeout=60)
        sets = fake.record.param_sets
    assert proc.returncode == 0, err
    # the point-mass law's estimate is its belief: the gains stay the defaults
    assert [n for n, _, _ in sets] == list(PX4_DEFAULT_GAINS)
    assert [v for _, v, _ in sets] == pytest.approx(list(PX4_DEFAULT_GAINS.values()))
    assert not any(armed for _, _, armed in sets)
    applied = json.loads(out)["rate_params_applied"]
    assert applied["error"] is None
    assert applied["applied"] == pytest.approx(PX4_DEFAULT_GAINS, rel=1e-6)


def test_a_flight_that_identified_the_mass_only_proposes_no_rate_gains(tmp_path):
    # the attitude path without motor outputs: the inertia is still the belief flown, so
    # no file claims gains scaled to it and nothing is set on the vehicle
    params = tmp_path / "rates.params"
    with FakeVehicle() as fake:
        proc = fly_subprocess(
            "--connect", fake.url, "--controller", FAKE_CONTROLLER, "--output", "attitude",
            "--json", *SHORT_FLIGHT, "--write-rate-params", str(params), "--apply-rate-params",
        )  # fmt: skip
        out, err = proc.communicate(timeout=60)
        assert fake.record.param_sets == []
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert not result["motor_outputs"]["used"]
    assert result["rate_params"]["written"] is False and not params.exists()
    assert "not identified" in result["rate_params"]["reason"]
    assert result["rate_params_applied"]["applied"] == {}
    assert "not identified" in result["rate_params_applied"]["error"]
    assert err.count("rate parameters not written: the inertia was not identified") == 1
    assert err.count("rate parameters not applied: the inertia was not identified") == 1


def test_no_inertia_is_identified_without_adaptation_or_usable_motor_outputs_on_attitude():
    from companion.rate_params_cli import inertia_not_identified

    assert "not adaptive" in inertia_not_identified("motors", False, None)
    assert "mass only" in inertia_not_identified("attitude", True, {"used": False})
    assert inertia_not_identified("attitude", True, {"used": True}) is None
    assert inertia_not_identified("motors", True, None) is None


def test_proposed_gains_scale_each_axis_and_refuse_an_unhealthy_estimate():
    from companion.rate_params import RateParamsError
    from companion.rate_params_cli import proposed_rate_gains

    believed = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.02]]
    found = [[0.011, 0, 0], [0, 0.01, 0], [0, 0, 0.02]]
    gains = proposed_rate_gains("px4", found, True, believed)
    assert gains["MC_ROLLRATE_P"] == pytest.approx(1.1 * PX4_DEFAULT_GAINS["MC_ROLLRATE_P"])
    assert gains["MC_PITCHRATE_P"] == pytest.approx(PX4_DEFAULT_GAINS["MC_PITCHRATE_P"])
    with pytest.raises(RateParamsError, match="no healthy inertia estimate"):
        proposed_rate_gains("px4", found, False, believed)
    with pytest.raises(RateParamsError, match="not adaptive"):
        proposed_rate_gains("px4", found, True, believed, "not adaptive: no inertia identified")

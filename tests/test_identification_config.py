"""The identifier's settings: bad values raise IdentificationError; the k1 prior."""

from dataclasses import replace

import pytest

from companion.identification import (
    PAPER_FORGETTING,
    IdentificationError,
    Identifier,
    IdentifierConfig,
    k1_error_prior_std,
    mass_forgetting,
)
from companion.identification.config import K1_PRIOR_STD_MIN
from companion.vehicle import default_nominal_path, load_vehicle


def test_running_mass_gate_must_be_non_negative():
    with pytest.raises(IdentificationError, match="running_mass_min_excitation"):
        IdentifierConfig(running_mass_min_excitation=-1.0)


@pytest.mark.parametrize("value", [0.0, -0.5, 1.5, float("nan")])
def test_mass_forgetting_must_be_in_the_unit_interval(value):
    with pytest.raises(IdentificationError, match="mass_forgetting"):
        IdentifierConfig(mass_forgetting=value)


def test_the_mass_forgets_nothing_by_default_and_follows_lambda_when_unset():
    nominal = load_vehicle(default_nominal_path())
    assert Identifier(nominal).mass.forgetting == 1.0
    assert Identifier(nominal).rotation.forgetting == PAPER_FORGETTING
    unset = IdentifierConfig(forgetting=0.9, mass_forgetting=None)
    assert mass_forgetting(unset) == 0.9
    assert Identifier(nominal, unset).mass.forgetting == 0.9


def test_the_k1_prior_is_the_configs_where_the_file_has_no_measured_k1():
    nominal = load_vehicle(default_nominal_path())
    assert k1_error_prior_std(nominal, IdentifierConfig()) == 0.05
    assert k1_error_prior_std(nominal, IdentifierConfig(k1_error_prior_std=None)) is None


def test_a_measured_k1_sets_the_prior_to_its_standard_deviation_with_a_floor():
    nominal = load_vehicle(default_nominal_path())
    measured = replace(nominal, k1_std_pct=0.04)
    assert k1_error_prior_std(measured, IdentifierConfig()) == pytest.approx(4e-4)
    exact = replace(nominal, k1_std_pct=1e-9)
    assert k1_error_prior_std(exact, IdentifierConfig()) == K1_PRIOR_STD_MIN


@pytest.mark.parametrize("name", ["warmup_s", "rotation_lag_settle_taus", "rotation_start_s"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_start_delays_must_be_finite_and_non_negative(name, value):
    with pytest.raises(IdentificationError, match=name):
        IdentifierConfig(**{name: value})


def test_mass_rows_wait_three_lag_time_constants_by_default():
    from companion.identification import WARMUP_LAG_TAUS, Identifier
    from companion.vehicle import family_paths, load_vehicle

    nominal = load_vehicle(family_paths("x650")[1])
    assert Identifier(nominal).mass_warmup_s == pytest.approx(WARMUP_LAG_TAUS * 0.055)
    # no lag model (measured rotor speeds): the regression's own warm-up
    no_lag = IdentifierConfig(command_lag_s=0.0)
    assert Identifier(nominal, no_lag).mass_warmup_s == no_lag.warmup_s
    assert Identifier(nominal, IdentifierConfig(mass_warmup_s=0.1)).mass_warmup_s == 0.1
    with pytest.raises(IdentificationError, match="mass_warmup_s"):
        IdentifierConfig(mass_warmup_s=-0.01)

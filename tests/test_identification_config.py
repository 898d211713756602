"""The identifier's settings: bad values raise IdentificationError."""

import pytest

from companion.identification import IdentificationError, IdentifierConfig


def test_running_mass_gate_must_be_non_negative():
    with pytest.raises(IdentificationError, match="running_mass_min_excitation"):
        IdentifierConfig(running_mass_min_excitation=-1.0)


def test_warmup_defaults_to_three_lag_time_constants():
    from companion.identification import WARMUP_LAG_TAUS, WARMUP_MIN_S, Identifier
    from companion.vehicle import family_paths, load_vehicle

    nominal = load_vehicle(family_paths("x650")[1])
    assert Identifier(nominal).warmup_s == pytest.approx(WARMUP_LAG_TAUS * 0.055)
    # measured rotor speeds need no lag model: the shortest warm-up
    assert Identifier(nominal, IdentifierConfig(command_lag_s=0.0)).warmup_s == WARMUP_MIN_S
    assert Identifier(nominal, IdentifierConfig(warmup_s=0.1)).warmup_s == 0.1
    with pytest.raises(IdentificationError, match="warmup_s"):
        IdentifierConfig(warmup_s=-0.01)

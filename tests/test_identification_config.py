"""The identifier's settings: bad values raise IdentificationError."""

import pytest

from companion.identification import IdentificationError, IdentifierConfig


def test_running_mass_gate_must_be_non_negative():
    with pytest.raises(IdentificationError, match="running_mass_min_excitation"):
        IdentifierConfig(running_mass_min_excitation=-1.0)


@pytest.mark.parametrize("name", ["warmup_s", "rotation_lag_settle_taus", "rotation_start_s"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_start_delays_must_be_finite_and_non_negative(name, value):
    with pytest.raises(IdentificationError, match=name):
        IdentifierConfig(**{name: value})

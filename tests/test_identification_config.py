"""The identifier's settings: bad values raise IdentificationError."""

import pytest

from companion.identification import IdentificationError, IdentifierConfig


def test_running_mass_gate_must_be_non_negative():
    with pytest.raises(IdentificationError, match="running_mass_min_excitation"):
        IdentifierConfig(running_mass_min_excitation=-1.0)

"""The vehicle file's error: names the entry and the file, and survives a process pool."""

import pickle

from companion.errors import CompanionError
from companion.vehicle import VehicleFileError


def test_error_names_file_and_entry_and_round_trips_through_pickle():
    err = VehicleFileError("body.mass_kg", "must be > 0, got -1.0", "x450_truth.toml")
    assert str(err) == "x450_truth.toml: body.mass_kg: must be > 0, got -1.0"
    assert isinstance(err, CompanionError)
    back = pickle.loads(pickle.dumps(err))
    assert (back.entry, back.message, back.source, str(back)) == (
        err.entry,
        err.message,
        err.source,
        str(err),
    )

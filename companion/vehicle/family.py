"""The shipped vehicle files and their lookup by family name."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from companion.vehicle.errors import VehicleFileError

DEFAULT_TRUTH_VEHICLE = "paper_truth.toml"
DEFAULT_NOMINAL_VEHICLE = "paper_nominal.toml"

FAMILY: tuple[str, ...] = ("paper", "racer5", "x450", "x650")
"""The shipped vehicles, the paper's first: each is ``<name>_truth.toml`` (what the SITL
flies) and ``<name>_nominal.toml`` (the companion's belief) in companion/vehicles/. Besides
the paper's vehicle: a 5-inch (0.68 kg), a 450-class (1.4 kg) and a 650-class camera carrier
(2.75 kg) with propeller-realistic rotors; each file says where its numbers come from."""


def packaged_vehicle_path(name: str) -> Path:
    """Path of a vehicle file shipped with the package (e.g. ``paper_truth.toml``)."""
    return Path(str(resources.files("companion") / "vehicles" / name))


def family_paths(name: str) -> tuple[Path, Path]:
    """(truth, nominal) paths of the shipped vehicle ``name``, one of :data:`FAMILY`."""
    if name not in FAMILY:
        raise VehicleFileError(
            "vehicle", f"unknown vehicle {name!r}, the shipped ones are {', '.join(FAMILY)}"
        )
    return packaged_vehicle_path(f"{name}_truth.toml"), packaged_vehicle_path(
        f"{name}_nominal.toml"
    )


def default_truth_path() -> Path:
    """The shipped truth vehicle the SITL flies by default."""
    return packaged_vehicle_path(DEFAULT_TRUTH_VEHICLE)


def default_nominal_path() -> Path:
    """The shipped nominal belief the companion uses by default."""
    return packaged_vehicle_path(DEFAULT_NOMINAL_VEHICLE)

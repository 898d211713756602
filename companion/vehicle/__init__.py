"""The vehicle file: one versioned, validated TOML description of a multirotor.

The one source of truth for vehicle parameters: the SITL loads the truth, the companion its
nominal belief. The package: :mod:`~companion.vehicle.description` (the value types
:class:`Vehicle`, :class:`Motor`, :class:`MotorCurve` and their invariants),
:mod:`~companion.vehicle.schema` (the file format: reading, validating, writing),
:mod:`~companion.vehicle.plausibility` (warnings for numbers no propeller multirotor has),
:mod:`~companion.vehicle.family` (the shipped vehicles by name) and
:mod:`~companion.vehicle.errors` (:class:`VehicleFileError`); the public names are importable
from ``companion.vehicle``.
"""

from companion.vehicle.description import (
    MAX_INERTIA_KG_M2,
    MAX_MASS_KG,
    MIN_INERTIA_KG_M2,
    MIN_MASS_KG,
    MOTOR_COUNT,
    PARAM_ERROR_TARGETS,
    SCHEMA_VERSION,
    SPIN_SIGN,
    Motor,
    MotorCurve,
    Vehicle,
)
from companion.vehicle.errors import VehicleFileError
from companion.vehicle.family import (
    DEFAULT_NOMINAL_VEHICLE,
    DEFAULT_TRUTH_VEHICLE,
    FAMILY,
    default_nominal_path,
    default_truth_path,
    family_paths,
    packaged_vehicle_path,
)
from companion.vehicle.plausibility import (
    HOVER_OMEGA_MARGIN,
    ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N,
    THRUST_TO_WEIGHT_RANGE,
    YAW_RATIO_RANGE_M,
    VehiclePlausibilityWarning,
    plausibility_findings,
)
from companion.vehicle.schema import (
    BODY_KEYS,
    HOVER_THRUST_MARGIN,
    MAX_FILE_BYTES,
    MAX_NESTING_DEPTH,
    MOTOR_KEYS,
    ROTOR_KEYS,
    TOP_KEYS,
    load_vehicle,
    read_limited_text,
    save_vehicle,
    vehicle_from_dict,
    vehicle_to_toml,
)

__all__ = [
    "BODY_KEYS",
    "DEFAULT_NOMINAL_VEHICLE",
    "DEFAULT_TRUTH_VEHICLE",
    "FAMILY",
    "HOVER_OMEGA_MARGIN",
    "HOVER_THRUST_MARGIN",
    "MAX_FILE_BYTES",
    "MAX_INERTIA_KG_M2",
    "MAX_MASS_KG",
    "MAX_NESTING_DEPTH",
    "MIN_INERTIA_KG_M2",
    "MIN_MASS_KG",
    "MOTOR_COUNT",
    "MOTOR_KEYS",
    "PARAM_ERROR_TARGETS",
    "ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N",
    "ROTOR_KEYS",
    "SCHEMA_VERSION",
    "SPIN_SIGN",
    "THRUST_TO_WEIGHT_RANGE",
    "TOP_KEYS",
    "YAW_RATIO_RANGE_M",
    "Motor",
    "MotorCurve",
    "Vehicle",
    "VehicleFileError",
    "VehiclePlausibilityWarning",
    "default_nominal_path",
    "default_truth_path",
    "family_paths",
    "load_vehicle",
    "packaged_vehicle_path",
    "plausibility_findings",
    "read_limited_text",
    "save_vehicle",
    "vehicle_from_dict",
    "vehicle_to_toml",
]

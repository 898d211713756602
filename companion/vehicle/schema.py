"""The vehicle file's schema: reading, validating and writing one versioned, validated TOML description of a multirotor.

The same format carries the SITL's truth and the companion's nominal belief; the bench
writes its motor section. Every quantity is SI, in the paper's frames: positions and
inertia about the centre of mass, in the body frame FLU (x forward, y left, z up).

Schema version 1::

    schema_version = 1
    name = "..."
    [body]
    mass_kg, gravity_m_s2, inertia_kg_m2 (3x3, FLU, about the CoM),
    drag_coefficient_n_s2_m2 (k_res of eq 8, per FLU body axis)
    [rotors]
    k1_n_m_s2 (yaw torque per omega^2), k2_n_s2 (thrust per omega^2),
    k1_std_pct (optional: one standard deviation of k1 as measured, percent of k1),
    motor_inertia_kg_m2, omega_min_rad_s, omega_max_rad_s, time_constant_s,
    pwm_min_us, pwm_max_us
    [[motor]]  (four of them, index 1..4 in PX4 quad-X order)
    index, position_flu_m (from the CoM), spin ("ccw" or "cw" seen from above),
    thrust_curve_pwm_us, thrust_curve_n (strictly increasing table)
"""

from __future__ import annotations

import difflib
import math
import os
import stat
import tomllib
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from companion.vehicle.description import (
    MOTOR_COUNT,
    SCHEMA_VERSION,
    SPIN_SIGN,
    Motor,
    MotorCurve,
    Vehicle,
    check_body,
    check_curve,
)
from companion.vehicle.errors import VehicleFileError
from companion.vehicle.plausibility import VehiclePlausibilityWarning, plausibility_findings

MAX_FILE_BYTES = 1 << 20
"""A vehicle file is a few kilobytes; anything above 1 MiB is not one (and /dev/zero never
ends)."""
MAX_NESTING_DEPTH = 8
"""Tables and arrays nest three deep in a vehicle file; deeper is not one."""
HOVER_THRUST_MARGIN = 1.1
"""The motors together must lift this many times the weight: at hover thrust alone nothing
is left to control with."""


def _require(table: Mapping[str, Any], key: str, prefix: str, source: str | None) -> Any:
    if key not in table:
        raise VehicleFileError(f"{prefix}{key}", "missing", source)
    return table[key]


def _number(
    table: Mapping[str, Any],
    key: str,
    prefix: str,
    source: str | None,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    value = _require(table, key, prefix, source)
    entry = f"{prefix}{key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise VehicleFileError(entry, f"must be a number, got {value!r}", source)
    value = float(value)
    if not math.isfinite(value):
        raise VehicleFileError(entry, f"must be finite, got {value}", source)
    if lo is not None and value <= lo:
        raise VehicleFileError(entry, f"must be > {lo}, got {value}", source)
    if hi is not None and value > hi:
        raise VehicleFileError(entry, f"must be <= {hi}, got {value}", source)
    return value


def _array(
    table: Mapping[str, Any], key: str, prefix: str, source: str | None, shape: tuple[int, ...]
) -> np.ndarray:
    value = _require(table, key, prefix, source)
    entry = f"{prefix}{key}"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise VehicleFileError(entry, f"must be numbers, got {value!r}", source) from exc
    if shape and arr.shape != shape:
        raise VehicleFileError(entry, f"must have shape {shape}, got {arr.shape}", source)
    if arr.ndim == 0:
        raise VehicleFileError(entry, "must be a list", source)
    if not np.all(np.isfinite(arr)):
        raise VehicleFileError(entry, "must be finite", source)
    return arr


TOP_KEYS = ("schema_version", "name", "body", "rotors", "motor")
BODY_KEYS = ("mass_kg", "inertia_kg_m2", "gravity_m_s2", "drag_coefficient_n_s2_m2")
ROTOR_KEYS = (
    "k1_n_m_s2",
    "k2_n_s2",
    "k1_std_pct",
    "motor_inertia_kg_m2",
    "omega_min_rad_s",
    "omega_max_rad_s",
    "time_constant_s",
    "pwm_min_us",
    "pwm_max_us",
)
MOTOR_KEYS = ("index", "position_flu_m", "spin", "thrust_curve_pwm_us", "thrust_curve_n")


def _check_keys(
    table: Mapping[str, Any], known: Sequence[str], prefix: str, source: str | None
) -> None:
    """:class:`VehicleFileError` for a key the format does not have (``mass_g = 700`` would
    otherwise be ignored while the file's real mass flies), with the nearest known key."""
    for key in table:
        if key in known:
            continue
        close = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
        hint = f"; did you mean {prefix}{close[0]}?" if close else f"; known: {', '.join(known)}"
        raise VehicleFileError(f"{prefix}{key}", f"unknown key{hint}", source)


def vehicle_from_dict(data: Mapping[str, Any], source: str | None = None) -> Vehicle:
    """Validate a parsed vehicle file; raise :class:`VehicleFileError` naming the bad entry,
    an unknown key included."""
    _check_keys(data, TOP_KEYS, "", source)
    version = _require(data, "schema_version", "", source)
    if version != SCHEMA_VERSION:
        raise VehicleFileError(
            "schema_version", f"unsupported {version!r}, this build reads {SCHEMA_VERSION}", source
        )
    name = str(data.get("name", "unnamed"))
    body = _require(data, "body", "", source)
    rotors = _require(data, "rotors", "", source)
    if not isinstance(body, Mapping) or not isinstance(rotors, Mapping):
        raise VehicleFileError("body/rotors", "must be tables", source)
    _check_keys(body, BODY_KEYS, "body.", source)
    _check_keys(rotors, ROTOR_KEYS, "rotors.", source)

    mass = _number(body, "mass_kg", "body.", source, lo=0)
    inertia = _array(body, "inertia_kg_m2", "body.", source, (3, 3))
    check_body(mass, inertia, source)
    gravity = _number(body, "gravity_m_s2", "body.", source, lo=0, hi=100)
    drag = _array(body, "drag_coefficient_n_s2_m2", "body.", source, (3,))
    if np.any(drag < 0):
        raise VehicleFileError("body.drag_coefficient_n_s2_m2", "must be >= 0", source)

    k1 = _number(rotors, "k1_n_m_s2", "rotors.", source, lo=0)
    k2 = _number(rotors, "k2_n_s2", "rotors.", source, lo=0)
    k1_std = (
        _number(rotors, "k1_std_pct", "rotors.", source, lo=0, hi=100)
        if "k1_std_pct" in rotors
        else None
    )
    motor_inertia = _number(rotors, "motor_inertia_kg_m2", "rotors.", source, lo=-1e-300)
    omega_min = _number(rotors, "omega_min_rad_s", "rotors.", source, lo=-1e-300)
    omega_max = _number(rotors, "omega_max_rad_s", "rotors.", source, lo=omega_min)
    tau = _number(rotors, "time_constant_s", "rotors.", source, lo=0, hi=10)
    pwm_min = _number(rotors, "pwm_min_us", "rotors.", source, lo=0)
    pwm_max = _number(rotors, "pwm_max_us", "rotors.", source, lo=pwm_min)

    motor_tables = _require(data, "motor", "", source)
    if not isinstance(motor_tables, Sequence) or len(motor_tables) != MOTOR_COUNT:
        raise VehicleFileError("motor", f"must list exactly {MOTOR_COUNT} motors", source)
    motors: dict[int, Motor] = {}
    for pos, table in enumerate(motor_tables):
        index = table.get("index") if isinstance(table, Mapping) else None
        if index not in range(1, MOTOR_COUNT + 1) or isinstance(index, bool):
            raise VehicleFileError(f"motor[{pos}].index", f"must be 1..4, got {index!r}", source)
        prefix = f"motor[{index}]."
        _check_keys(table, MOTOR_KEYS, prefix, source)
        if index in motors:
            raise VehicleFileError(f"{prefix}index", "appears twice", source)
        position = _array(table, "position_flu_m", prefix, source, (3,))
        spin = _require(table, "spin", prefix, source)
        if spin not in SPIN_SIGN:
            raise VehicleFileError(f"{prefix}spin", f"must be 'ccw' or 'cw', got {spin!r}", source)
        pwm = _array(table, "thrust_curve_pwm_us", prefix, source, ())
        thrust = _array(table, "thrust_curve_n", prefix, source, ())
        curve = MotorCurve(pwm_us=pwm, thrust_n=thrust)
        check_curve(curve, f"motor[{index}]", pwm_min, pwm_max, source)
        motors[index] = Motor(index=index, position_flu_m=position, spin=spin, curve=curve)

    ordered = tuple(motors[i] for i in range(1, MOTOR_COUNT + 1))
    _check_can_hover(mass, gravity, ordered, source)
    return Vehicle(
        name=name,
        mass_kg=mass,
        inertia_kg_m2=inertia,
        gravity_m_s2=gravity,
        drag_coefficient_n_s2_m2=drag,
        k1_n_m_s2=k1,
        k2_n_s2=k2,
        k1_std_pct=k1_std,
        motor_inertia_kg_m2=motor_inertia,
        omega_min_rad_s=omega_min,
        omega_max_rad_s=omega_max,
        time_constant_s=tau,
        pwm_min_us=pwm_min,
        pwm_max_us=pwm_max,
        motors=ordered,
        source=source,
    )


def _check_can_hover(
    mass_kg: float, gravity_m_s2: float, motors: Sequence[Motor], source: str | None
) -> None:
    """The motors' curves at full command must lift the weight with a margin."""
    max_thrust_n = sum(float(m.curve.thrust_n[-1]) for m in motors)
    weight_n = mass_kg * gravity_m_s2
    if max_thrust_n < HOVER_THRUST_MARGIN * weight_n:
        raise VehicleFileError(
            "body.mass_kg",
            f"the vehicle cannot hover: its motors give at most {max_thrust_n:.3g} N together, "
            f"it weighs {weight_n:.3g} N (at least {HOVER_THRUST_MARGIN:g} times that is needed)",
            source,
        )


def _depth(value: Any) -> int:
    """How deeply tables and arrays nest in a parsed TOML value (a scalar is 0)."""
    if isinstance(value, Mapping):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


def read_limited_text(path: Path, limit_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``limit_bytes``; :class:`VehicleFileError`
    (entry ``file``) otherwise. Devices and FIFOs are refused before reading; at most
    ``limit_bytes + 1`` bytes are read."""
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise VehicleFileError("file", f"cannot read: {exc.strerror or exc}", source) from exc
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise VehicleFileError("file", "not a regular file", source)
        data = os.read(fd, limit_bytes + 1)
    except OSError as exc:
        raise VehicleFileError("file", f"cannot read: {exc.strerror or exc}", source) from exc
    finally:
        os.close(fd)
    if len(data) > limit_bytes:
        raise VehicleFileError("file", f"larger than {limit_bytes} bytes", source)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise VehicleFileError(
            "file", f"not UTF-8 text (byte {exc.start}: {data[exc.start]:#04x})", source
        ) from exc


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle file; :class:`VehicleFileError` names what is wrong.

    Each of :func:`plausibility_findings` is a :class:`VehiclePlausibilityWarning` naming the
    file (the vehicle still loads: the paper's own numbers are not a propeller's).
    """
    path = Path(path)
    source = str(path)
    text = read_limited_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleFileError("file", f"not valid TOML: {exc}", source) from exc
    except RecursionError as exc:
        raise VehicleFileError("file", "not a vehicle file: nested too deeply", source) from exc
    if _depth(data) > MAX_NESTING_DEPTH:
        raise VehicleFileError(
            "file", f"not a vehicle file: nested deeper than {MAX_NESTING_DEPTH}", source
        )
    vehicle = vehicle_from_dict(data, source)
    for finding in plausibility_findings(vehicle):
        warnings.warn(f"{path.name}: {finding}", VehiclePlausibilityWarning, stacklevel=2)
    return vehicle


def _fmt(value: float) -> str:
    return repr(float(value))


def _fmt_list(values: np.ndarray) -> str:
    return "[" + ", ".join(_fmt(v) for v in np.ravel(values)) + "]"


def vehicle_to_toml(vehicle: Vehicle) -> str:
    """Serialise a vehicle to TOML text that :func:`load_vehicle` reads back identically."""
    inertia = ", ".join(_fmt_list(row) for row in vehicle.inertia_kg_m2)
    lines = [
        f"schema_version = {SCHEMA_VERSION}",
        f"name = {_toml_string(vehicle.name)}",
        "",
        "[body]",
        f"mass_kg = {_fmt(vehicle.mass_kg)}",
        f"gravity_m_s2 = {_fmt(vehicle.gravity_m_s2)}",
        "# about the centre of mass, body FLU axes",
        f"inertia_kg_m2 = [{inertia}]",
        "# k_res of eq (8) per body FLU axis",
        f"drag_coefficient_n_s2_m2 = {_fmt_list(vehicle.drag_coefficient_n_s2_m2)}",
        "",
        "[rotors]",
        f"k1_n_m_s2 = {_fmt(vehicle.k1_n_m_s2)}",
        f"k2_n_s2 = {_fmt(vehicle.k2_n_s2)}",
    ]
    if vehicle.k1_std_pct is not None:
        lines += [
            "# one standard deviation of k1 as measured, percent of k1",
            f"k1_std_pct = {_fmt(vehicle.k1_std_pct)}",
        ]
    lines += [
        f"motor_inertia_kg_m2 = {_fmt(vehicle.motor_inertia_kg_m2)}",
        f"omega_min_rad_s = {_fmt(vehicle.omega_min_rad_s)}",
        f"omega_max_rad_s = {_fmt(vehicle.omega_max_rad_s)}",
        f"time_constant_s = {_fmt(vehicle.time_constant_s)}",
        f"pwm_min_us = {_fmt(vehicle.pwm_min_us)}",
        f"pwm_max_us = {_fmt(vehicle.pwm_max_us)}",
    ]
    for m in vehicle.motors:
        lines += [
            "",
            "[[motor]]",
            f"index = {m.index}",
            f"position_flu_m = {_fmt_list(m.position_flu_m)}",
            f'spin = "{m.spin}"',
            f"thrust_curve_pwm_us = {_fmt_list(m.curve.pwm_us)}",
            f"thrust_curve_n = {_fmt_list(m.curve.thrust_n)}",
        ]
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'


def save_vehicle(vehicle: Vehicle, path: str | Path) -> None:
    """Write a vehicle file atomically (a crash leaves the old file or the new one)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(vehicle_to_toml(vehicle), encoding="utf-8")
    tmp.replace(path)

"""The vehicle file: one versioned, validated TOML description of a multirotor.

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
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import CompanionError

SCHEMA_VERSION = 1
MOTOR_COUNT = 4
SPIN_SIGN = {"ccw": 1, "cw": -1}
"""Sign of the rotor's angular momentum about body z (up): ccw seen from above is +z."""

DEFAULT_TRUTH_VEHICLE = "paper_truth.toml"
DEFAULT_NOMINAL_VEHICLE = "paper_nominal.toml"

MAX_FILE_BYTES = 1 << 20
"""A vehicle file is a few kilobytes; anything above 1 MiB is not one (and /dev/zero never
ends)."""
MAX_NESTING_DEPTH = 8
"""Tables and arrays nest three deep in a vehicle file; deeper is not one."""
MIN_MASS_KG = 1e-3
MAX_MASS_KG = 1000.0
MIN_INERTIA_KG_M2 = 1e-9
MAX_INERTIA_KG_M2 = 1e4
"""Principal moments of inertia outside these bounds belong to no multirotor."""
HOVER_THRUST_MARGIN = 1.1
"""The motors together must lift this many times the weight: at hover thrust alone nothing
is left to control with."""
FAMILY: tuple[str, ...] = ("paper", "racer5", "x450", "x650")
"""The shipped vehicles, the paper's first: each is ``<name>_truth.toml`` (what the SITL
flies) and ``<name>_nominal.toml`` (the companion's belief) in companion/vehicles/. Besides
the paper's vehicle: a 5-inch (0.68 kg), a 450-class (1.4 kg) and a 650-class camera carrier
(2.75 kg) with propeller-realistic rotors; each file says where its numbers come from."""


YAW_RATIO_RANGE_M = (0.005, 0.05)
"""Plausible k1/k2 (yaw torque per thrust) for a propeller: C_P D / (2 pi C_T), which is
0.01-0.03 m for real propellers from 5 to 18 inches (C_P/C_T 0.3-0.6, D 0.13-0.46 m)."""
ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N = 1e-4
"""Plausible rotor inertia per newton of hover thrust. A rotor's inertia is about half a
uniform rod's, 0.5 m_p D^2 / 12, plus the motor bell's; at hover (40-60 % throttle) real rotors
give 0.5e-5 (5-inch) .. 3.5e-5 (18-inch carbon, 35 g, ~12 N) kg m^2/N, and heavier rotors
would need more mass per newton than any propeller has. The bound is 3x the heaviest."""
THRUST_TO_WEIGHT_RANGE = (1.5, 8.0)
"""Below 1.5 a multirotor has no authority left to manoeuvre; above 8 only racers fly."""
HOVER_OMEGA_MARGIN = 0.1
"""Hover rotor speeds closer than this fraction of omega_min..omega_max to either limit
leave the controller too little room to steer."""


class VehiclePlausibilityWarning(UserWarning):
    """A vehicle file's numbers are implausible for a propeller multirotor; it still loads.

    :func:`load_vehicle` warns once per finding of :func:`plausibility_findings`; the console
    scripts print each as one line on stderr.
    """


class VehicleFileError(CompanionError):
    """A vehicle file is missing, unreadable or has an entry out of range; names the entry."""

    def __init__(self, entry: str, message: str, source: str | None = None) -> None:
        self.entry = entry
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{entry}: {message}")

    def __reduce__(self) -> tuple:
        # rebuilt from its own arguments, so it crosses a process pool intact
        return (type(self), (self.entry, self.message, self.source))


@dataclass(frozen=True)
class MotorCurve:
    """Static thrust of one motor against its command: a strictly increasing table.

    Thrust between table points is linearly interpolated; commands outside the table are
    clipped to its ends.
    """

    pwm_us: np.ndarray
    thrust_n: np.ndarray

    def thrust_at_pwm_n(self, pwm_us: float | np.ndarray) -> float | np.ndarray:
        """Thrust in N for a PWM pulse width in microseconds."""
        return np.interp(pwm_us, self.pwm_us, self.thrust_n)

    def pwm_for_thrust_us(self, thrust_n: float | np.ndarray) -> float | np.ndarray:
        """Inverse of :meth:`thrust_at_pwm_n`; clipped to the table's ends."""
        return np.interp(thrust_n, self.thrust_n, self.pwm_us)


@dataclass(frozen=True)
class Motor:
    """One rotor: where it is, which way it spins and what thrust its command gives."""

    index: int
    position_flu_m: np.ndarray
    spin: str
    curve: MotorCurve

    @property
    def spin_sign(self) -> int:
        """+1 for ccw (angular momentum along +z body), -1 for cw."""
        return SPIN_SIGN[self.spin]


PARAM_ERROR_TARGETS = ("all", "mass", "Ix", "Iy", "Iz", "products")
"""What :meth:`Vehicle.with_param_error` can make wrong."""


@dataclass(frozen=True)
class Vehicle:
    """A validated vehicle description (see the module docstring for the file format)."""

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    gravity_m_s2: float
    drag_coefficient_n_s2_m2: np.ndarray
    k1_n_m_s2: float
    k2_n_s2: float
    motor_inertia_kg_m2: float
    omega_min_rad_s: float
    omega_max_rad_s: float
    time_constant_s: float
    pwm_min_us: float
    pwm_max_us: float
    motors: tuple[Motor, ...]
    schema_version: int = SCHEMA_VERSION
    source: str | None = field(default=None, compare=False)

    @property
    def motor_positions_flu_m(self) -> np.ndarray:
        """4x3 array of motor positions from the centre of mass, FLU, in motor order."""
        return np.array([m.position_flu_m for m in self.motors])

    @property
    def spin_signs(self) -> np.ndarray:
        """Rotor angular-momentum signs s_i (+1 ccw, -1 cw) in motor order."""
        return np.array([m.spin_sign for m in self.motors], dtype=float)

    def pwm_from_normalized_us(self, command: float | np.ndarray) -> float | np.ndarray:
        """Map a normalised motor command 0..1 to PWM microseconds (linear)."""
        return self.pwm_min_us + np.asarray(command) * (self.pwm_max_us - self.pwm_min_us)

    def normalized_from_pwm(self, pwm_us: float | np.ndarray) -> float | np.ndarray:
        """Map PWM microseconds to the normalised motor command 0..1 (linear)."""
        return (np.asarray(pwm_us) - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)

    def hover_thrusts_n(self) -> np.ndarray:
        """Rotor thrusts (N, motor order) of zero torque and a collective equal to the weight.

        Eq (2) in thrust F_i = k2 omega_i^2: sum y_i F_i = 0, sum x_i F_i = 0,
        sum s_i (k1/k2) F_i = 0, sum F_i = M g. Not checked: an entry <= 0 means no hover.
        """
        pos = self.motor_positions_flu_m
        rows = np.vstack(
            [pos[:, 1], pos[:, 0], self.spin_signs * (self.k1_n_m_s2 / self.k2_n_s2), np.ones(4)]
        )
        return np.linalg.solve(rows, np.array([0.0, 0.0, 0.0, self.mass_kg * self.gravity_m_s2]))

    def with_body(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> Vehicle:
        """The same vehicle with another mass and inertia tensor (validated)."""
        out = replace(self, mass_kg=float(mass_kg), inertia_kg_m2=np.array(inertia_kg_m2))
        _check_body(out.mass_kg, out.inertia_kg_m2, out.source)
        return out

    def with_param_error(self, error: float, target: str = "all") -> Vehicle:
        """The paper's wrong-parameter belief: mass and inertia scaled by (1 + error), or
        only the part of them ``target`` names (:data:`PARAM_ERROR_TARGETS`: "mass", a
        principal moment "Ix", "Iy", "Iz", or the "products" of inertia)."""
        if not math.isfinite(error) or error <= -1.0:
            raise VehicleFileError("param_error", f"must be finite and > -1, got {error}")
        scale = 1.0 + error
        mass, inertia = self.mass_kg, np.array(self.inertia_kg_m2, dtype=float)
        if target == "all":
            mass, inertia = mass * scale, inertia * scale
        elif target == "mass":
            mass *= scale
        elif target in ("Ix", "Iy", "Iz"):
            k = "xyz".index(target[1])
            inertia[k, k] *= scale
        elif target == "products":
            diag = np.diag(np.diag(inertia))
            inertia = diag + (inertia - diag) * scale
        else:
            raise VehicleFileError(
                "param_error_target", f"must be one of {PARAM_ERROR_TARGETS}, got {target!r}"
            )
        return self.with_body(mass, inertia)

    def with_motor_curves(self, curves: Mapping[int, MotorCurve]) -> Vehicle:
        """The same vehicle with the thrust curves of the given motors (by index) replaced."""
        motors = tuple(
            replace(m, curve=curves[m.index]) if m.index in curves else m for m in self.motors
        )
        for m in motors:
            _check_curve(m.curve, f"motor[{m.index}]", self.pwm_min_us, self.pwm_max_us, None)
        return replace(self, motors=motors)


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


def _check_body(mass_kg: float, inertia: np.ndarray, source: str | None) -> None:
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise VehicleFileError("body.mass_kg", f"must be > 0, got {mass_kg}", source)
    if not MIN_MASS_KG <= mass_kg <= MAX_MASS_KG:
        raise VehicleFileError(
            "body.mass_kg",
            f"must be within {MIN_MASS_KG:g}..{MAX_MASS_KG:g} kg, got {mass_kg:g}",
            source,
        )
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise VehicleFileError("body.inertia_kg_m2", "must be a finite 3x3 matrix", source)
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12):
        raise VehicleFileError("body.inertia_kg_m2", "must be symmetric", source)
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0:
        raise VehicleFileError(
            "body.inertia_kg_m2", f"must be positive definite, eigenvalues {eig}", source
        )
    if eig.min() < MIN_INERTIA_KG_M2 or eig.max() > MAX_INERTIA_KG_M2:
        raise VehicleFileError(
            "body.inertia_kg_m2",
            f"principal moments must be within {MIN_INERTIA_KG_M2:g}..{MAX_INERTIA_KG_M2:g} "
            f"kg m^2, got {eig}",
            source,
        )
    # A physical rigid body's principal moments obey the triangle inequality.
    if eig.max() > eig.sum() - eig.max() + 1e-12:
        raise VehicleFileError(
            "body.inertia_kg_m2", f"violates the triangle inequality, eigenvalues {eig}", source
        )


def _check_curve(
    curve: MotorCurve, prefix: str, pwm_min: float, pwm_max: float, source: str | None
) -> None:
    pwm, thrust = curve.pwm_us, curve.thrust_n
    if pwm.ndim != 1 or pwm.shape != thrust.shape or pwm.size < 2:
        raise VehicleFileError(
            f"{prefix}.thrust_curve_pwm_us",
            "and thrust_curve_n must be lists of the same length, at least 2",
            source,
        )
    if np.any(np.diff(pwm) <= 0):
        raise VehicleFileError(f"{prefix}.thrust_curve_pwm_us", "must strictly increase", source)
    if pwm[0] < pwm_min or pwm[-1] > pwm_max:
        raise VehicleFileError(
            f"{prefix}.thrust_curve_pwm_us",
            f"must lie within rotors.pwm_min_us..pwm_max_us ({pwm_min}..{pwm_max})",
            source,
        )
    if np.any(thrust < 0) or np.any(np.diff(thrust) <= 0):
        raise VehicleFileError(
            f"{prefix}.thrust_curve_n", "must be >= 0 and strictly increase", source
        )


TOP_KEYS = ("schema_version", "name", "body", "rotors", "motor")
BODY_KEYS = ("mass_kg", "inertia_kg_m2", "gravity_m_s2", "drag_coefficient_n_s2_m2")
ROTOR_KEYS = (
    "k1_n_m_s2",
    "k2_n_s2",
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
    _check_body(mass, inertia, source)
    gravity = _number(body, "gravity_m_s2", "body.", source, lo=0, hi=100)
    drag = _array(body, "drag_coefficient_n_s2_m2", "body.", source, (3,))
    if np.any(drag < 0):
        raise VehicleFileError("body.drag_coefficient_n_s2_m2", "must be >= 0", source)

    k1 = _number(rotors, "k1_n_m_s2", "rotors.", source, lo=0)
    k2 = _number(rotors, "k2_n_s2", "rotors.", source, lo=0)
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
        _check_curve(curve, f"motor[{index}]", pwm_min, pwm_max, source)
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


def plausibility_findings(vehicle: Vehicle) -> tuple[str, ...]:
    """What is implausible about a valid vehicle for a propeller multirotor, one line each.

    Checks the yaw ratio k1/k2 (:data:`YAW_RATIO_RANGE_M`), the rotor inertia per newton of
    hover thrust (:data:`ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N`), the thrust-to-weight
    ratio of the motors' curves capped at k2 omega_max^2 (:data:`THRUST_TO_WEIGHT_RANGE`) and
    the hover speeds' distance to the limits (:data:`HOVER_OMEGA_MARGIN`). A vehicle that
    cannot hover at all is not judged on its hover speeds here.
    """
    findings = []
    ratio_m = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
    lo, hi = YAW_RATIO_RANGE_M
    if not lo <= ratio_m <= hi:
        findings.append(
            f"yaw ratio k1/k2 = {ratio_m:.3g} m is outside {lo}..{hi} m "
            "(real propellers: 0.01-0.03 m)"
        )
    weight_n = vehicle.mass_kg * vehicle.gravity_m_s2
    per_n = vehicle.motor_inertia_kg_m2 / (weight_n / MOTOR_COUNT)
    if per_n > ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N:
        findings.append(
            f"rotor inertia {vehicle.motor_inertia_kg_m2:.3g} kg m^2 is {per_n:.3g} kg m^2 "
            f"per N of hover thrust, above {ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N:g} "
            "(real rotors: 0.5e-5..3.5e-5)"
        )
    top_n = vehicle.k2_n_s2 * vehicle.omega_max_rad_s**2
    max_thrust_n = sum(min(float(m.curve.thrust_n[-1]), top_n) for m in vehicle.motors)
    lo, hi = THRUST_TO_WEIGHT_RANGE
    if not lo <= max_thrust_n / weight_n <= hi:
        findings.append(f"thrust-to-weight {max_thrust_n / weight_n:.2f} is outside {lo}..{hi}")
    thrust = vehicle.hover_thrusts_n()
    if np.all(thrust > 0):
        omega = np.sqrt(thrust / vehicle.k2_n_s2)
        span = vehicle.omega_max_rad_s - vehicle.omega_min_rad_s
        low = vehicle.omega_min_rad_s + HOVER_OMEGA_MARGIN * span
        high = vehicle.omega_max_rad_s - HOVER_OMEGA_MARGIN * span
        if omega.min() < low or omega.max() > high:
            findings.append(
                f"hover rotor speeds {omega.min():.0f}..{omega.max():.0f} rad/s are within "
                f"{HOVER_OMEGA_MARGIN:.0%} of the limits {vehicle.omega_min_rad_s:g}.."
                f"{vehicle.omega_max_rad_s:g} rad/s"
            )
    return tuple(findings)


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

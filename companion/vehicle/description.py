"""The vehicle value types: a validated multirotor description, its motors and thrust curves.

The invariants a description keeps (body and curve checks) live here too, so that a derived
vehicle (:meth:`Vehicle.with_body`, :meth:`Vehicle.with_motor_curves`) is as valid as a loaded one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from companion.vehicle.errors import VehicleFileError

SCHEMA_VERSION = 1
MOTOR_COUNT = 4
SPIN_SIGN = {"ccw": 1, "cw": -1}
"""Sign of the rotor's angular momentum about body z (up): ccw seen from above is +z."""

MIN_MASS_KG = 1e-3
MAX_MASS_KG = 1000.0
MIN_INERTIA_KG_M2 = 1e-9
MAX_INERTIA_KG_M2 = 1e4
"""Principal moments of inertia outside these bounds belong to no multirotor."""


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
    k1_std_pct: float | None = None
    """One standard deviation of ``k1_n_m_s2`` as measured (percent of it; a bench with a
    torque sensor writes it), None where k1 is not a measurement. The identifier's prior
    on the k1 error."""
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
        check_body(out.mass_kg, out.inertia_kg_m2, out.source)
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
            check_curve(m.curve, f"motor[{m.index}]", self.pwm_min_us, self.pwm_max_us, None)
        return replace(self, motors=motors)


def check_body(mass_kg: float, inertia: np.ndarray, source: str | None) -> None:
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


def check_curve(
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

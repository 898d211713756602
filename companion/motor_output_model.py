"""Reported motor outputs to rotor speeds and wrench, on the companion's nominal vehicle file.

The flight controller reports the motor outputs it applied: PWM pulse widths (PX4
ACTUATOR_OUTPUT_STATUS, ArduPilot SERVO_OUTPUT_RAW) or, with ESC telemetry, the rotor speeds
(ESC_STATUS rpm). :class:`MotorOutputModel` turns one report into rotor speeds and the wrench
the identifier takes; :func:`identifier_for_motor_outputs` sets the identifier up for the
kind of report. Pure: numbers in, numbers out.

Conversion (:class:`MotorOutputModel`):

- PWM: each motor's thrust from its own thrust curve, F_i = curve_i(pwm_i), then the
  commanded rotor speed omega_i = sqrt(F_i / k2) within [omega_min, omega_max] (what the
  rotor settles at). The rotors lag such a command, so the identifier keeps its lag model.
- rpm: omega_i = rpm_i * 2 pi / 60, measured: the identifier's lag model is off, and the
  wrench is eq (2) of the nominal file on these speeds, (U1, U2, U3, U0) = A omega^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from companion.errors import CompanionError
from companion.identification import IdentifierConfig
from companion.model import allocation_matrix
from companion.vehicle import MOTOR_COUNT, Vehicle

KIND_PWM = "pwm"
KIND_RPM = "rpm"
KINDS = (KIND_PWM, KIND_RPM)
RAD_S_PER_RPM = 2.0 * math.pi / 60.0


class MotorOutputError(CompanionError, ValueError):
    """Motor outputs of the wrong shape or kind."""


def identifier_for_motor_outputs(config: IdentifierConfig, kind: str) -> IdentifierConfig:
    """The identifier's settings for outputs of ``kind``.

    Commanded PWM keeps the lag model (the rotors lag the command) and the terms for the
    torques a bench calibration leaves wrong. Measured rotor speeds (rpm) need no lag model
    (``command_lag_s`` = 0), and their thrust k2 omega^2 bypasses the PWM thrust curves whose
    per-motor errors those terms mostly absorb: they are off (measured with outputs at
    50 Hz: the worst principal moment 3.6 % with them, 1.2 % without, on the same seeds).
    """
    if kind not in KINDS:
        raise MotorOutputError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == KIND_RPM:
        return replace(
            config,
            mass_only=False,
            command_lag_s=0.0,
            identify_com_offset=False,
            identify_yaw_coefficient=False,
            identify_thrust_mismatch=False,
        )
    return replace(config, mass_only=False)


class MotorOutputModel:
    """Reported motor outputs to rotor speeds and wrench, on the nominal vehicle file."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._k2 = float(vehicle.k2_n_s2)
        self._omega_min = float(vehicle.omega_min_rad_s)
        self._omega_max = float(vehicle.omega_max_rad_s)
        self._curves = [m.curve for m in vehicle.motors]
        self._rows = [[float(v) for v in row] for row in allocation_matrix(vehicle)]
        self.time_constant_s = float(vehicle.time_constant_s)
        """The rotors' lag behind the command (s), the nominal file's."""

    def omega_from_pwm(self, pwm_us: Sequence[float]) -> list[float]:
        """Rotor speeds (rad/s) the motors settle at for PWM pulse widths (us), motor order."""
        values = _four(pwm_us, "PWM")
        out = []
        for pwm, curve in zip(values, self._curves, strict=True):
            thrust = float(curve.thrust_at_pwm_n(pwm))
            omega = math.sqrt(max(thrust, 0.0) / self._k2)
            out.append(min(max(omega, self._omega_min), self._omega_max))
        return out

    @staticmethod
    def omega_from_rpm(rpm: Sequence[float]) -> list[float]:
        """Rotor speeds (rad/s) of ESC rpm readings, motor order."""
        return [abs(v) * RAD_S_PER_RPM for v in _four(rpm, "rpm")]

    def omega(self, kind: str, values: Sequence[float]) -> list[float]:
        """Rotor speeds (rad/s) of reported ``values`` of ``kind`` (pwm or rpm)."""
        if kind == KIND_PWM:
            return self.omega_from_pwm(values)
        if kind == KIND_RPM:
            return self.omega_from_rpm(values)
        raise MotorOutputError(f"kind must be one of {KINDS}, got {kind!r}")

    def wrench(self, omega_rad_s: Sequence[float]) -> tuple[float, float, float, float]:
        """(U1, U2, U3, U0): torque FLU (N m) and collective thrust (N) of eq (2)."""
        w2 = [w * w for w in omega_rad_s]
        r = self._rows
        return (
            r[0][0] * w2[0] + r[0][1] * w2[1] + r[0][2] * w2[2] + r[0][3] * w2[3],
            r[1][0] * w2[0] + r[1][1] * w2[1] + r[1][2] * w2[2] + r[1][3] * w2[3],
            r[2][0] * w2[0] + r[2][1] * w2[1] + r[2][2] * w2[2] + r[2][3] * w2[3],
            r[3][0] * w2[0] + r[3][1] * w2[1] + r[3][2] * w2[2] + r[3][3] * w2[3],
        )


def _four(values: Sequence[float], what: str) -> list[float]:
    out = [float(v) for v in list(values)[:MOTOR_COUNT]]
    if len(out) != MOTOR_COUNT or not all(math.isfinite(v) for v in out):
        raise MotorOutputError(f"need {MOTOR_COUNT} finite {what} values, got {values!r}")
    return out

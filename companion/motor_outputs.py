"""The flight controller's reported motor outputs as the identifier's applied command.

On the attitude path the companion does not command the motors; the flight controller's
mixer does, and reports what it applied: PWM pulse widths (PX4 ACTUATOR_OUTPUT_STATUS,
ArduPilot SERVO_OUTPUT_RAW) or, with ESC telemetry, the rotor speeds (ESC_STATUS rpm).
This module turns those reports into what :class:`companion.identification.Identifier`
takes (rotor speeds, torque FLU and collective thrust), through the companion's nominal
vehicle file, and pairs them in time with the measured states. Pure: numbers in, numbers
out; the time of every sample is an input (the flight controller's clock, s).

Conversion (:class:`MotorOutputModel`):

- PWM: each motor's thrust from its own thrust curve, F_i = curve_i(pwm_i), then the
  commanded rotor speed omega_i = sqrt(F_i / k2) within [omega_min, omega_max] (what the
  rotor settles at). The rotors lag such a command, so the identifier keeps its lag model.
- rpm: omega_i = rpm_i * 2 pi / 60, measured: the identifier's lag model is off, and the
  wrench is eq (2) of the nominal file on these speeds, (U1, U2, U3, U0) = A omega^2.

Alignment (:class:`MotorOutputAligner`): the identifier wants, per call, the state measured
at t_k and the command applied over (t_{k-1}, t_k]. States arrive at the control rate;
motor outputs at their own (lower) rate, later than the states of the same instant (the
link's latency, the stream's phase). States are buffered until the motor outputs cover the
period, then paired:

- a PWM output is the command the mixer wrote at its timestamp and holds until its next
  cycle, so the period (t_{k-1}, t_k] gets the outputs at t_{k-1}, interpolated linearly
  between the two reports that bracket it (exact when they come every cycle);
- measured speeds are instants, so the period gets the mean of the wrench at its two ends
  (trapezoid), each interpolated between the bracketing reports.

A period whose bracketing reports are further apart than ``max_gap_s`` is not paired (the
outputs are too sparse there); states older than ``buffer_s`` behind the newest that the
outputs never covered are dropped. Both are counted.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from companion.errors import CompanionError
from companion.identification import IdentifierConfig
from companion.model import allocation_matrix
from companion.vehicle import MOTOR_COUNT, Vehicle

KIND_PWM = "pwm"
KIND_RPM = "rpm"
KINDS = (KIND_PWM, KIND_RPM)
RAD_S_PER_RPM = 2.0 * math.pi / 60.0
DEFAULT_MAX_GAP_S = 0.1
"""Reports further apart than this leave the periods between them unpaired (at 10 Hz or
slower the outputs say too little about the torques the rate loop applies)."""
DEFAULT_BUFFER_S = 1.0
"""States the outputs have not covered within this much newer data are dropped."""
_HISTORY = 64
"""Motor-output reports kept for interpolation (a quarter second at 250 Hz)."""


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


@dataclass(frozen=True)
class AlignedSample:
    """One period for the identifier: the state at its end and the command over it.

    Attributes:
        state: the measured state at the period's end (whatever the caller buffered).
        t_s: the state's time, s (flight controller clock).
        omega_rad_s: rotor speeds: the commanded ones (pwm) or the period's mean (rpm).
        torque_flu_n_m: the period's torque, FLU, N m (eq 2 on the speeds).
        thrust_n: the period's collective thrust, N.
    """

    state: Any
    t_s: float
    omega_rad_s: list[float]
    torque_flu_n_m: tuple[float, float, float]
    thrust_n: float


class MotorOutputAligner:
    """Pairs motor-output reports with buffered states (see the module docstring).

    Args:
        model: the conversion on the nominal vehicle.
        kind: ``pwm`` (commanded outputs) or ``rpm`` (measured rotor speeds).
        max_gap_s: reports further apart than this leave the periods between unpaired.
        buffer_s: states this far behind the newest, never covered, are dropped.
    """

    def __init__(
        self,
        model: MotorOutputModel,
        kind: str,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
        buffer_s: float = DEFAULT_BUFFER_S,
    ) -> None:
        if kind not in KINDS:
            raise MotorOutputError(f"kind must be one of {KINDS}, got {kind!r}")
        for name, value in (("max_gap_s", max_gap_s), ("buffer_s", buffer_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise MotorOutputError(f"{name} must be finite and > 0, got {value}")
        self.model = model
        self.kind = kind
        self.max_gap_s = float(max_gap_s)
        self.buffer_s = float(buffer_s)
        self._states: deque[tuple[float, Any]] = deque()
        self._prev_t: float | None = None
        self._times: list[float] = []
        self._omegas: list[list[float]] = []
        self.paired = 0
        self.dropped = 0
        self.reports = 0

    @property
    def latest_report_s(self) -> float | None:
        """Time of the newest motor-output report, s (None before any)."""
        return self._times[-1] if self._times else None

    def add_state(self, t_s: float, state: Any) -> None:
        """Buffer a measured state at ``t_s`` (states in time order; a repeat is ignored)."""
        t = float(t_s)
        newest = self._states[-1][0] if self._states else self._prev_t
        if newest is not None and not t > newest:
            return
        self._states.append((t, state))

    def add_report(self, t_s: float, values: Sequence[float]) -> None:
        """A motor-output report (PWM us or rpm, motor order) stamped ``t_s``; reports out of
        order or repeated are ignored."""
        t = float(t_s)
        if self._times and not t > self._times[-1]:
            return
        omega = self.model.omega(self.kind, values)
        self._times.append(t)
        self._omegas.append(omega)
        self.reports += 1
        if len(self._times) > _HISTORY:
            del self._times[0], self._omegas[0]

    def take_ready(self) -> list[AlignedSample]:
        """The periods the reports now cover, in time order (each returned once)."""
        out: list[AlignedSample] = []
        states = self._states
        times = self._times
        rpm = self.kind == KIND_RPM
        while states:
            t, state = states[0]
            prev = self._prev_t
            if prev is None:
                self._prev_t = t
                states.popleft()
                continue
            need = t if rpm else prev
            if not times or times[-1] < need:
                # not covered yet: wait, unless the state is too old to ever be
                if states[-1][0] - t > self.buffer_s:
                    states.popleft()
                    self._prev_t = t
                    self.dropped += 1
                    continue
                break
            states.popleft()
            self._prev_t = t
            start = self._at(prev)
            if start is None:
                self.dropped += 1
                continue
            if rpm:
                end = self._at(t)
                if end is None:
                    self.dropped += 1
                    continue
                w0, w1 = self.model.wrench(start), self.model.wrench(end)
                u = [0.5 * (a + b) for a, b in zip(w0, w1, strict=True)]
                omega = [0.5 * (a + b) for a, b in zip(start, end, strict=True)]
            else:
                omega = start
                u = list(self.model.wrench(omega))
            self.paired += 1
            out.append(AlignedSample(state, t, omega, (u[0], u[1], u[2]), u[3]))
        return out

    def _at(self, t: float) -> list[float] | None:
        """Rotor speeds at ``t`` interpolated between the bracketing reports (None: no
        report at or before ``t``, or the bracket wider than ``max_gap_s``)."""
        times = self._times
        i = bisect_right(times, t)
        if i == 0:
            return None
        t0, w0 = times[i - 1], self._omegas[i - 1]
        if t0 == t:
            return list(w0)
        if i == len(times):
            return None
        t1, w1 = times[i], self._omegas[i]
        if t1 - t0 > self.max_gap_s:
            return None
        a = (t - t0) / (t1 - t0)
        return [x + a * (y - x) for x, y in zip(w0, w1, strict=True)]


def _four(values: Sequence[float], what: str) -> list[float]:
    out = [float(v) for v in list(values)[:MOTOR_COUNT]]
    if len(out) != MOTOR_COUNT or not all(math.isfinite(v) for v in out):
        raise MotorOutputError(f"need {MOTOR_COUNT} finite {what} values, got {values!r}")
    return out

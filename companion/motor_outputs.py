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

Between sparse reports (:class:`InterSampleFit`). The rate loop's output carries the sensors'
noise and the companion's own setpoint noise through the flight controller's gains, most of
it above 25 Hz (on the paper vehicle in light turbulence about 2 rad/s^2 rms of angular
acceleration equivalent, as large as the manoeuvre's content below 2 Hz). Reports at 50 Hz
sample one mixer cycle in five, so that content aliases into the identifier's band, where the
measured motion has no counterpart (the rotors' lag and the body filter it out of the gyro):
an equation error of random sign, 6-26 % on the principal moments after one eight, none
without sensor noise (0.2 %). No filter after the sampling can take it out. What does is
that the flight controller's command is a fixed, nearly linear function of inputs the
companion knows at every control period: the measured attitude and rates it corrects and the
setpoint the companion sent (:func:`rate_loop_inputs`). So the aligner fits, on the reports
themselves, each motor's speed as a linear function of those inputs (on second differences
between consecutive reports, where the slow content cancels), and adds to the interpolation
between two reports what that fit says the inputs did in between:
omega^2(t) = interp(omega^2)(t) + K (x(t) - interp(x)(t)). At every report the correction is 0;
with reports at every control period it vanishes. Until the fit has enough reports, such a
period is paired for its thrust only (:attr:`AlignedSample.torque_known` False: the mass
adapts from the first period, the inertia waits for the fit).

Measured rotor speeds (rpm) need the same fit. The rotors' lag (18-55 ms in the family)
passes a sixth to a twelfth of that content at 25-50 Hz, and reports at 50 Hz alias it
just the same: interpolated alone, on racer5 (hover, seed 2) the principal moments came
out 2.7 % wrong with the sensors' noise on, 0.23 % with ideal sensors, against 0.09 % for
PWM at 50 Hz. A speed at t answers the commands before t through the lag, and omega^2
follows the commanded omega^2 through it to first order, so for rpm the fit takes the
inputs through the nominal lag, x_lag(t_k) = a x_lag(t_k-1) + (1 - a) x(t_k-1) with
a = exp(-dt / time_constant_s): racer5's 2.7 % became 0.18 %. What is left on the paper
vehicle is ESC_STATUS's whole rpm: with its yaw coefficient k1/k2 = 5 m the rounding is
white yaw-torque noise in the identifier's band (ideal sensors, 50 Hz: 0.53 % with it,
0.03 % without).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from companion import frames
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


FIT_MEMORY_S = 2.0
"""Time constant of the inter-sample fit's forgetting (the rate loop's gains in motor speed
change with the operating point: omega goes as the square root of the thrust)."""
FIT_MIN_REPORTS_PER_INPUT = 2
"""The inter-sample fit is used once it has this many second differences per input."""
_FIT_RIDGE = 1e-4
"""Relative ridge on the fit's normal equations (each input's own scale). With exact sensors
the inputs' second differences span few directions (the rate quotients move together), and
at 1e-9 the gain was left free along the others: a take-off's setpoint steps then put
errors into the thrust (racer5 take-off, rpm at 50 Hz, ideal sensors, still air: mass
1.25 %, tracking 26.8 mm against 5.3 mm; PWM on the paper vehicle 0.64 %, 18.2 mm). 1e-4
takes that out (0.01 %, 5.3 mm) and moved the noisy flights by under 0.01 % (PWM and rpm at
50 Hz, x650, racer5 and paper, seeds 0-1, both starts)."""
RATE_DOT_TERMS = 4
"""Difference quotients of the measured rates among the inputs: this period's and the three
before. A rate loop's D term low-passes them (PX4: IMU_DGYRO_CUTOFF), so it reaches back a
few periods; with this period's alone the inputs between two reports at 50 Hz were
reconstructed 3 times less closely (x650, roll and pitch)."""
RATE_LOOP_INPUTS = 10 + 3 * RATE_DOT_TERMS
"""Length of :func:`rate_loop_inputs`'s vector."""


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


def rate_loop_inputs(
    euler_rad: Sequence[float],
    rate_flu_rad_s: Sequence[float],
    rate_dots_flu_rad_s2: Sequence[Sequence[float]],
    attitude_target_nwu_flu: Sequence[float],
    rate_target_flu_rad_s: Sequence[float],
    thrust_n: float,
) -> list[float]:
    """What the flight controller's attitude and rate loops act on, at one control period.

    The attitude error 2 vec(q^-1 q_sp) (body FLU, rad; ``q`` of the measured ZYX Euler
    angles, ``q_sp`` the attitude target sent), the rate target sent (FLU, rad/s), the
    measured rates (FLU, rad/s), their difference quotients (rad/s^2, this period's and
    earlier ones', newest first: :data:`RATE_DOT_TERMS` of them in the aligner) and the
    thrust sent (N). The loops are close to linear in these, which is what
    :class:`InterSampleFit` relies on.
    """
    qw, qx, qy, qz = (float(v) for v in frames.quat_from_euler(np.asarray(euler_rad, float)))
    sw, sx, sy, sz = (float(v) for v in attitude_target_nwu_flu)
    # q^-1 (x) q_sp
    ew = qw * sw + qx * sx + qy * sy + qz * sz
    ex = qw * sx - qx * sw - qy * sz + qz * sy
    ey = qw * sy + qx * sz - qy * sw - qz * sx
    ez = qw * sz - qx * sy + qy * sx - qz * sw
    k = 2.0 if ew >= 0.0 else -2.0
    return [
        k * ex, k * ey, k * ez,
        *(float(v) for v in rate_target_flu_rad_s),
        *(float(v) for v in rate_flu_rad_s),
        *(float(v) for rate_dot in rate_dots_flu_rad_s2 for v in rate_dot),
        float(thrust_n),
    ]  # fmt: skip


class InterSampleFit:
    """Rotor speeds as a linear function of the rate loop's inputs, fitted on sparse reports.

    For three consecutive reports a, b, c at t_a < t_b < t_c the second difference
    d(v) = v_b - ((t_c - t_b) v_a + (t_b - t_a) v_c) / (t_c - t_a) of the squared speeds
    (omega^2, in which the wrench is linear) and of the inputs x is formed (the content slow
    against the report interval cancels), and d(omega^2) = K^T d(x) is fitted by least squares with exponential forgetting
    (:data:`FIT_MEMORY_S`). :meth:`gain` is None until there are
    :data:`FIT_MIN_REPORTS_PER_INPUT` second differences per input.
    """

    def __init__(self, n_inputs: int, memory_s: float = FIT_MEMORY_S) -> None:
        if n_inputs < 1:
            raise MotorOutputError(f"n_inputs must be >= 1, got {n_inputs}")
        if not (math.isfinite(memory_s) and memory_s > 0.0):
            raise MotorOutputError(f"memory_s must be finite and > 0, got {memory_s}")
        self.n_inputs = n_inputs
        self.memory_s = float(memory_s)
        self._gram = np.zeros((n_inputs, n_inputs))
        self._cross = np.zeros((n_inputs, MOTOR_COUNT))
        self._last: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._gain: np.ndarray | None = None
        self._stale = True
        self.differences = 0

    def add(self, t_s: float, x: Sequence[float], omega_rad_s: Sequence[float]) -> None:
        """A report at ``t_s``: its speeds and the inputs at its time."""
        xa = np.asarray(x, dtype=float)
        wa = np.asarray(omega_rad_s, dtype=float) ** 2
        if xa.shape != (self.n_inputs,) or not np.all(np.isfinite(xa)):
            return
        last = self._last
        last.append((float(t_s), xa, wa))
        if len(last) > 3:
            del last[0]
        if len(last) < 3:
            return
        (ta, xa_, wa_), (tb, xb, wb), (tc, xc, wc) = last
        span = tc - ta
        if not span > 0.0:
            return
        fa, fc = (tc - tb) / span, (tb - ta) / span
        dx = xb - (fa * xa_ + fc * xc)
        dw = wb - (fa * wa_ + fc * wc)
        keep = math.exp(-(tc - tb) / self.memory_s)
        self._gram *= keep
        self._gram += np.outer(dx, dx)
        self._cross *= keep
        self._cross += np.outer(dx, dw)
        self.differences += 1
        self._stale = True

    def gain(self) -> np.ndarray | None:
        """K (inputs x motors, in omega^2), or None while the fit has too few differences."""
        if self.differences < FIT_MIN_REPORTS_PER_INPUT * self.n_inputs:
            return None
        if self._stale:
            g = self._gram.copy()
            diag = np.diag(g)
            g[np.diag_indices_from(g)] += _FIT_RIDGE * diag + np.finfo(float).tiny
            try:
                self._gain = np.linalg.solve(g, self._cross)
            except np.linalg.LinAlgError:
                self._gain = None
            self._stale = False
        return self._gain


@dataclass(frozen=True)
class AlignedSample:
    """One period for the identifier: the state at its end and the command over it.

    Attributes:
        state: the measured state at the period's end (whatever the caller buffered).
        t_s: the state's time, s (flight controller clock).
        omega_rad_s: rotor speeds: the commanded ones (pwm) or the period's mean (rpm).
        torque_flu_n_m: the period's torque, FLU, N m (eq 2 on the speeds).
        thrust_n: the period's collective thrust, N.
        torque_known: False while the period lies between two sparse reports and the
            inter-sample fit is not ready: its thrust is good, its torques carry the aliased
            rate-loop noise (for the identifier's mass rows only).
    """

    state: Any
    t_s: float
    omega_rad_s: list[float]
    torque_flu_n_m: tuple[float, float, float]
    thrust_n: float
    torque_known: bool = True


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
        # the rate loop's inputs: at each report (None where not known) and their history
        self._xs: list[np.ndarray | None] = []
        self._in_times: list[float] = []
        self._in_xs: list[np.ndarray] = []
        self._prev_rate: tuple[float, list[float]] | None = None
        self._rate_dots: deque[list[float]] = deque(
            [[0.0, 0.0, 0.0]] * RATE_DOT_TERMS, maxlen=RATE_DOT_TERMS
        )
        # reports newer than the newest inputs: fitted once the inputs reach them
        self._waiting: deque[tuple[float, list[float]]] = deque()
        # rpm: (time, the inputs then, the inputs through the rotors' lag up to then)
        self._lagged: tuple[float, np.ndarray, np.ndarray] | None = None
        self.fit = InterSampleFit(RATE_LOOP_INPUTS)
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

    def add_inputs(
        self,
        t_s: float,
        euler_rad: Sequence[float],
        rate_flu_rad_s: Sequence[float],
        attitude_target_nwu_flu: Sequence[float],
        rate_target_flu_rad_s: Sequence[float],
        thrust_n: float,
    ) -> None:
        """What the flight controller's loops act on at ``t_s`` (the state measured then
        and the setpoint sent for it, see :func:`rate_loop_inputs`), for the fit between
        sparse reports. Optional: without them the periods between reports are interpolated
        linearly. In time order (a repeat is ignored). For measured speeds (rpm) the fit
        takes the inputs through the nominal rotor lag (:attr:`MotorOutputModel.time_constant_s`),
        as the speeds take the commands."""
        t = float(t_s)
        times = self._in_times
        if times and not t > times[-1]:
            return
        rate = [float(v) for v in rate_flu_rad_s]
        prev = self._prev_rate
        dots = self._rate_dots
        if prev is not None:
            dt = t - prev[0]
            dots.appendleft([(a - b) / dt for a, b in zip(rate, prev[1], strict=True)])
        self._prev_rate = (t, rate)
        x = np.array(
            rate_loop_inputs(
                euler_rad, rate, dots, attitude_target_nwu_flu, rate_target_flu_rad_s, thrust_n
            )
        )
        if self.kind == KIND_RPM:
            # measured speeds follow the commands through the rotors' lag: the speed at t
            # answers the inputs before t, the lag's discrete step w_k = a w_k-1 + (1-a) c_k-1
            x_now, lagged = x, self._lagged
            if lagged is not None:
                t_prev, x_prev, lagged_prev = lagged
                a = math.exp(-(t - t_prev) / self.model.time_constant_s)
                x = a * lagged_prev + (1.0 - a) * x_prev
            self._lagged = (t, x_now, x)
        times.append(t)
        self._in_xs.append(x)
        waiting = self._waiting
        while waiting and waiting[0][0] <= t:
            t_r, omega = waiting.popleft()
            x_r = self._inputs_at(t_r)
            i = bisect_right(self._times, t_r) - 1
            if x_r is not None and i >= 0 and self._times[i] == t_r:
                self._xs[i] = x_r
                self.fit.add(t_r, x_r, omega)
        # keep what the states and reports still waiting can ask for
        if t - times[0] > 2.0 * self.buffer_s:
            cut = bisect_right(times, t - self.buffer_s)
            del times[:cut], self._in_xs[:cut]

    def _inputs_at(self, t: float) -> np.ndarray | None:
        """The rate loop's inputs at ``t``, interpolated between the bracketing ones (None
        outside their span)."""
        times = self._in_times
        i = bisect_right(times, t)
        if i == 0:
            return None
        if times[i - 1] == t:
            return self._in_xs[i - 1]
        if i == len(times):
            return None
        t0, t1 = times[i - 1], times[i]
        a = (t - t0) / (t1 - t0)
        x0 = self._in_xs[i - 1]
        return x0 + a * (self._in_xs[i] - x0)

    def add_report(self, t_s: float, values: Sequence[float]) -> None:
        """A motor-output report (PWM us or rpm, motor order) stamped ``t_s``; reports out of
        order or repeated are ignored."""
        t = float(t_s)
        if self._times and not t > self._times[-1]:
            return
        omega = self.model.omega(self.kind, values)
        x = self._inputs_at(t)
        self._times.append(t)
        self._omegas.append(omega)
        self._xs.append(x)
        if x is not None:
            self.fit.add(t, x, omega)
        elif not self._in_times or t > self._in_times[-1]:
            self._waiting.append((t, omega))
        self.reports += 1
        if len(self._times) > _HISTORY:
            del self._times[0], self._omegas[0], self._xs[0]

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
            # rpm: the period's wrench is of both its ends
            known = not (self._fit_pending(prev) or (rpm and self._fit_pending(t)))
            out.append(AlignedSample(state, t, omega, (u[0], u[1], u[2]), u[3], known))
        return out

    def _fit_pending(self, t: float) -> bool:
        """True for a period starting (rpm: or ending) at ``t`` between two reports while the
        inputs come but the inter-sample fit is not ready: interpolated alone, its torques
        carry the aliased noise the fit takes out (on the x650 at 50 Hz 35 times the fitted
        error; used for the inertia, the first second of a hover start biased the estimate
        after the whole eight by 3-4 %), so they are marked unknown
        (:attr:`AlignedSample.torque_known`)."""
        if self._prev_rate is None or self.fit.gain() is not None:
            return False
        times = self._times
        i = bisect_right(times, t)
        return not (i > 0 and times[i - 1] == t)

    def _at(self, t: float) -> list[float] | None:
        """Rotor speeds at ``t`` between the bracketing reports (None: no report at or
        before ``t``, or the bracket wider than ``max_gap_s``): their squares (the thrusts,
        in which the wrench is linear) interpolated linearly, plus what the rate loop's
        inputs did in between through :attr:`fit` when it has them."""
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
        w2 = [x * x + a * (y * y - x * x) for x, y in zip(w0, w1, strict=True)]
        gain = self.fit.gain()
        x0, x1 = self._xs[i - 1], self._xs[i]
        x = None if gain is None or x0 is None or x1 is None else self._inputs_at(t)
        if x is not None:
            # what the inputs did between the two reports, through the fitted rate loop
            correction = ((x - (x0 + a * (x1 - x0))) @ gain).tolist()
            w2 = [v + c for v, c in zip(w2, correction, strict=True)]
        return [math.sqrt(v) if v > 0.0 else 0.0 for v in w2]


def _four(values: Sequence[float], what: str) -> list[float]:
    out = [float(v) for v in list(values)[:MOTOR_COUNT]]
    if len(out) != MOTOR_COUNT or not all(math.isfinite(v) for v in out):
        raise MotorOutputError(f"need {MOTOR_COUNT} finite {what} values, got {values!r}")
    return out

"""The flight controller's reported motor outputs as the identifier's applied command.

On the attitude path the companion does not command the motors; the flight controller's
mixer does, and reports what it applied: PWM pulse widths (PX4 ACTUATOR_OUTPUT_STATUS,
ArduPilot SERVO_OUTPUT_RAW) or, with ESC telemetry, the rotor speeds (ESC_STATUS rpm).
This module turns those reports into what :class:`companion.identification.Identifier`
takes (rotor speeds, torque FLU and collective thrust), through the companion's nominal
vehicle file, and pairs them in time with the measured states. Pure: numbers in, numbers
out; the time of every sample is an input (the flight controller's clock, s).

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

Between sparse reports the aligner adds what the rate loop's inputs did
(:mod:`companion.inter_sample_fit`); the reports are turned into rotor speeds and wrench by
:class:`MotorOutputModel` (:mod:`companion.motor_output_model`).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.inter_sample_fit import (
    FIT_MEMORY_S,
    FIT_MIN_REPORTS_PER_INPUT,
    RATE_DOT_TERMS,
    RATE_LOOP_INPUTS,
    InterSampleFit,
    rate_loop_inputs,
)
from companion.motor_output_model import (
    KIND_PWM,
    KIND_RPM,
    KINDS,
    RAD_S_PER_RPM,
    MotorOutputError,
    MotorOutputModel,
    identifier_for_motor_outputs,
)

__all__ = [
    "DEFAULT_BUFFER_S",
    "DEFAULT_MAX_GAP_S",
    "FIT_MEMORY_S",
    "FIT_MIN_REPORTS_PER_INPUT",
    "KINDS",
    "KIND_PWM",
    "KIND_RPM",
    "RAD_S_PER_RPM",
    "RATE_DOT_TERMS",
    "RATE_LOOP_INPUTS",
    "AlignedSample",
    "InterSampleFit",
    "MotorOutputAligner",
    "MotorOutputError",
    "MotorOutputModel",
    "identifier_for_motor_outputs",
    "rate_loop_inputs",
]

DEFAULT_MAX_GAP_S = 0.1
"""Reports further apart than this leave the periods between them unpaired (at 10 Hz or
slower the outputs say too little about the torques the rate loop applies)."""
DEFAULT_BUFFER_S = 1.0
"""States the outputs have not covered within this much newer data are dropped."""
_HISTORY = 64
"""Motor-output reports kept for interpolation (a quarter second at 250 Hz)."""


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

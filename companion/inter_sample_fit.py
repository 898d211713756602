"""Rotor speeds between sparse motor-output reports, from the rate loop's inputs.

The aligner (:mod:`companion.motor_outputs`) interpolates between two motor-output reports;
this fit (:class:`InterSampleFit`) adds what the rate loop did in between. The rate loop's
output carries the sensors' noise and the companion's own setpoint noise through the flight
controller's gains, most of it above 25 Hz (on the paper vehicle in light turbulence about 2
rad/s^2 rms of angular acceleration equivalent, as large as the manoeuvre's content below 2
Hz). Reports at 50 Hz sample one mixer cycle in five, so that content aliases into the
identifier's band, where the measured motion has no counterpart (the rotors' lag and the body
filter it out of the gyro): an equation error of random sign, 6-26 % on the principal moments
after one eight, none without sensor noise (0.2 %). No filter after the sampling can take it
out. What does is that the flight controller's command is a fixed, nearly linear function of
inputs the companion knows at every control period: the measured attitude and rates it
corrects and the setpoint the companion sent (:func:`rate_loop_inputs`). So the aligner fits,
on the reports themselves, each motor's speed as a linear function of those inputs (on second
differences between consecutive reports, where the slow content cancels), and adds to the
interpolation between two reports what that fit says the inputs did in between: omega^2(t) =
interp(omega^2)(t) + K (x(t) - interp(x)(t)). At every report the correction is 0; with
reports at every control period it vanishes. Until the fit has enough reports, such a period
is paired for its thrust only (:attr:`companion.motor_outputs.AlignedSample.torque_known`
False: the mass adapts from the first period, the inertia waits for the fit).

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
from collections.abc import Sequence

import numpy as np

from companion import frames
from companion.motor_output_model import MotorOutputError
from companion.vehicle import MOTOR_COUNT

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

"""The mixer: body torque and collective thrust to per-motor commands, for one vehicle file
(the inverse of eq (2), each motor through the inverse of its own thrust curve)."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

import numpy as np

from companion.vehicle import MOTOR_COUNT, Vehicle


class Allocator:
    """Torque and collective thrust to per-motor normalised commands, for one vehicle file.

    Inverts eq (2) in thrust form, (U1, U2, U3, U0) = B F with F_i = k2 w_i^2 and
    B = [[y_i], [-x_i], [-s_i k1/k2], [1]], so F = B^-1 U. When a motor would leave its
    thrust range the collective is shifted first, then roll/pitch torque is scaled down, and
    yaw torque only gets the room that remains (PX4's mixer priorities without air-mode).
    """

    def __init__(self, vehicle: Vehicle) -> None:
        pos = vehicle.motor_positions_flu_m
        ratio = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
        b = np.array(
            [pos[:, 1], -pos[:, 0], -vehicle.spin_signs * ratio, np.ones(MOTOR_COUNT)], dtype=float
        )
        inv = np.linalg.inv(b)
        self.b = b
        self._cols = [tuple(float(v) for v in inv[:, j]) for j in range(4)]
        k2 = vehicle.k2_n_s2
        self.thrust_min_n = tuple(
            max(float(m.curve.thrust_n[0]), k2 * vehicle.omega_min_rad_s**2) for m in vehicle.motors
        )
        self.thrust_max_n = tuple(
            min(float(m.curve.thrust_n[-1]), k2 * vehicle.omega_max_rad_s**2)
            for m in vehicle.motors
        )
        self._tables = [
            ([float(v) for v in m.curve.thrust_n], [float(v) for v in m.curve.pwm_us])
            for m in vehicle.motors
        ]
        self._pwm_min = float(vehicle.pwm_min_us)
        self._pwm_span = float(vehicle.pwm_max_us - vehicle.pwm_min_us)

    def motor_thrusts_n(self, torque_flu_n_m: Sequence[float], thrust_n: float) -> list[float]:
        """Per-motor thrust (N) that best gives the torque (FLU, N*m) and collective thrust (N)."""
        c_roll, c_pitch, c_yaw, c_thrust = self._cols
        u1, u2, u3 = torque_flu_n_m
        lo, hi = self.thrust_min_n, self.thrust_max_n
        base = [c_thrust[i] * thrust_n for i in range(MOTOR_COUNT)]
        rp = [c_roll[i] * u1 + c_pitch[i] * u2 for i in range(MOTOR_COUNT)]
        yaw = [c_yaw[i] * u3 for i in range(MOTOR_COUNT)]

        # The largest roll/pitch share s in [0, 1] for which one common shift c fits every
        # motor: lo_i - b_i - s r_i <= hi_j - b_j - s r_j for all pairs (i, j).
        scale = 1.0
        for i in range(MOTOR_COUNT):
            for j in range(MOTOR_COUNT):
                slope = rp[j] - rp[i]
                if slope > 0.0:
                    room = (hi[j] - base[j]) - (lo[i] - base[i])
                    scale = min(scale, max(room, 0.0) / slope)
        f = [base[i] + scale * rp[i] for i in range(MOTOR_COUNT)]
        c_lo = max(lo[0] - f[0], lo[1] - f[1], lo[2] - f[2], lo[3] - f[3])
        c_hi = min(hi[0] - f[0], hi[1] - f[1], hi[2] - f[2], hi[3] - f[3])
        # shift the collective only as far as needed (towards the limits' overlap)
        shift = min(max(0.0, c_lo), c_hi) if c_lo <= c_hi else 0.5 * (c_lo + c_hi)
        f = [v + shift for v in f]
        # the largest share of the yaw torque that keeps every motor in range
        share = 1.0
        for i in range(MOTOR_COUNT):
            y = yaw[i]
            if y > 0.0 and f[i] + y > hi[i]:
                share = min(share, max(0.0, (hi[i] - f[i]) / y))
            elif y < 0.0 and f[i] + y < lo[i]:
                share = min(share, max(0.0, (lo[i] - f[i]) / y))
        return [min(max(f[i] + share * yaw[i], lo[i]), hi[i]) for i in range(MOTOR_COUNT)]

    def commands_for_thrusts(self, thrust_n: Sequence[float]) -> list[float]:
        """Normalised 0..1 commands whose steady-state thrusts are ``thrust_n`` (each curve)."""
        out = []
        for f, (thrust_tab, pwm_tab) in zip(thrust_n, self._tables, strict=True):
            pwm = interp(thrust_tab, pwm_tab, f)
            out.append(min(max((pwm - self._pwm_min) / self._pwm_span, 0.0), 1.0))
        return out

    def thrusts_for_commands(self, command: Sequence[float]) -> list[float]:
        """Steady-state thrust (N) of each motor at normalised commands (through each curve)."""
        return [
            interp(pwm_tab, thrust_tab, self._pwm_min + c * self._pwm_span)
            for c, (thrust_tab, pwm_tab) in zip(command, self._tables, strict=True)
        ]

    def pwm_for_commands_us(self, command: Sequence[float]) -> list[float]:
        """PWM pulse widths (us) of normalised commands."""
        return [self._pwm_min + c * self._pwm_span for c in command]


def interp(xs: Sequence[float], ys: Sequence[float], x: float) -> float:
    """Piecewise-linear table lookup clipped to the table's ends (as numpy.interp)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, x)
    x0 = xs[i - 1]
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (xs[i] - x0)

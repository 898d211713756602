"""The wrench the motors applied over one control period, as the regression takes it: the
commanded rotor speeds clipped to what each motor can reach, carried through the first-order
lag model, the period's mean of omega_i^2 (thrust, torques, eq 2 on the nominal geometry)
and of omega_i (the rotors' momentum) in closed form. Plain floats: the identifier calls it
every control period."""

from __future__ import annotations

import math
from collections.abc import Iterable

from companion.vehicle import Vehicle


class AppliedWrench:
    """The period's applied wrench from the commanded rotor speeds (see the module docstring).

    Args:
        nominal: the belief whose geometry, k1, k2, rotor inertia, speed limits and thrust
            curves map the speeds to the wrench.
        lag_s: time constant of the lag between the commanded and the actual rotor speeds;
            0: no lag model (the commanded wrench, given by the caller, is taken as applied).
    """

    def __init__(self, nominal: Vehicle, lag_s: float) -> None:
        self.lag_s = float(lag_s)
        self._im = float(nominal.motor_inertia_kg_m2)
        self._spin = tuple(float(s) for s in nominal.spin_signs)
        pos = nominal.motor_positions_flu_m
        k1, k2 = float(nominal.k1_n_m_s2), float(nominal.k2_n_s2)
        self.allocation_flat = (
            *(k2 * float(y) for y in pos[:, 1]),
            *(-k2 * float(x) for x in pos[:, 0]),
            *(-k1 * s for s in self._spin),
            k2,
        )
        """(roll, pitch, yaw torque per omega_i^2 for the four motors, then k2)."""
        # the speeds each motor can reach: the allocation's limits, and the ends of the
        # motor's thrust curve (a thrust beyond the curve is clipped to its end by the
        # command map, whatever the allocation asked)
        w_lo, w_hi = float(nominal.omega_min_rad_s), float(nominal.omega_max_rad_s)
        limits = []
        for m in nominal.motors:
            lo = math.sqrt(float(m.curve.thrust_n[0]) / k2) if k2 > 0.0 else w_lo
            hi = math.sqrt(float(m.curve.thrust_n[-1]) / k2) if k2 > 0.0 else w_hi
            limits += [min(max(lo, w_lo), w_hi), min(max(hi, w_lo), w_hi)]
        self._omega_limits = tuple(limits)
        # (dt, exp(-dt/lag), c1, c2) of the lag model for the last period length
        self._lag_coef = (-1.0, 1.0, 1.0, 1.0)
        self._omega_lag: tuple[float, ...] | None = None

    def period(
        self,
        dt: float,
        omega_rad_s: list[float],
        torque_flu_n_m: Iterable[float],
        thrust_n: float,
    ) -> tuple[float, ...]:
        """The period of ``dt`` s that ends now, commanded ``omega_rad_s``: returns (U0, U1,
        U2, U3 (N, N m, body FLU), the rotors' momentum about z as the period's mean and at
        its start (N m s), the period's mean omega_i^2 of the four motors). Without a lag
        model the wrench is ``torque_flu_n_m`` and ``thrust_n``. ``dt`` <= 0 (the first
        period) takes the rotors at the command."""
        o0, o1, o2, o3 = omega_rad_s
        # the speeds the motors can reach (a saturated command gives no more)
        lo0, hi0, lo1, hi1, lo2, hi2, lo3, hi3 = self._omega_limits
        o0 = lo0 if o0 < lo0 else (hi0 if o0 > hi0 else o0)
        o1 = lo1 if o1 < lo1 else (hi1 if o1 > hi1 else o1)
        o2 = lo2 if o2 < lo2 else (hi2 if o2 > hi2 else o2)
        o3 = lo3 if o3 < lo3 else (hi3 if o3 > hi3 else o3)
        s0, s1, s2, s3 = self._spin
        lag = self.lag_s
        if not lag > 0.0:
            u1, u2, u3 = (float(v) for v in torque_flu_n_m)
            hz = self._im * (s0 * o0 + s1 * o1 + s2 * o2 + s3 * o3)
            return (float(thrust_n), u1, u2, u3, hz, hz,
                    o0 * o0, o1 * o1, o2 * o2, o3 * o3)  # fmt: skip
        # rotor speeds along the lag w' = (w_cmd - w) / tau over the period, the period's
        # mean of w^2 (thrust, torques) and of w (rotor momentum), in closed form
        w0 = self._omega_lag
        if w0 is None or dt <= 0.0:
            w0 = (o0, o1, o2, o3)
        if dt > 0.0:
            lag_coef = self._lag_coef
            if lag_coef[0] == dt:  # the usual case: the same period as the last
                _, a, c1, c2 = lag_coef
            else:
                a = math.exp(-dt / lag)
                c1 = lag * (1.0 - a) / dt
                c2 = lag * (1.0 - a * a) / (2.0 * dt)
                self._lag_coef = (dt, a, c1, c2)
        else:
            a = c1 = c2 = 1.0
        d0, d1, d2, d3 = w0[0] - o0, w0[1] - o1, w0[2] - o2, w0[3] - o3
        im = self._im
        h_start = im * (s0 * w0[0] + s1 * w0[1] + s2 * w0[2] + s3 * w0[3])
        self._omega_lag = (o0 + d0 * a, o1 + d1 * a, o2 + d2 * a, o3 + d3 * a)
        m0 = o0 * o0 + 2.0 * o0 * d0 * c1 + d0 * d0 * c2
        m1 = o1 * o1 + 2.0 * o1 * d1 * c1 + d1 * d1 * c2
        m2 = o2 * o2 + 2.0 * o2 * d2 * c1 + d2 * d2 * c2
        m3 = o3 * o3 + 2.0 * o3 * d3 * c1 + d3 * d3 * c2
        (bx0, bx1, bx2, bx3, by0, by1, by2, by3,
         bz0, bz1, bz2, bz3, k2) = self.allocation_flat  # fmt: skip
        hz = im * (
            s0 * (o0 + d0 * c1) + s1 * (o1 + d1 * c1) + s2 * (o2 + d2 * c1) + s3 * (o3 + d3 * c1)
        )
        return (
            k2 * (m0 + m1 + m2 + m3),
            bx0 * m0 + bx1 * m1 + bx2 * m2 + bx3 * m3,
            by0 * m0 + by1 * m1 + by2 * m2 + by3 * m3,
            bz0 * m0 + bz1 * m1 + bz2 * m2 + bz3 * m3,
            hz,
            h_start,
            m0, m1, m2, m3,
        )  # fmt: skip

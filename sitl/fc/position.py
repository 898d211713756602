"""The position loop of Hold, take-off and landing: P on position, PID on velocity (PX4's
default MPC gains), to a normalised thrust vector (NWU, fraction of the maximum thrust)."""

from __future__ import annotations

import math

# PX4 multicopter position-controller defaults (MPC_*), SI.
XY_POS_P = 0.95
Z_POS_P = 1.0
XY_VEL_P = 1.8
XY_VEL_I = 0.4
XY_VEL_D = 0.2
Z_VEL_P = 4.0
Z_VEL_I = 2.0
XY_VEL_MAX_M_S = 2.0
Z_VEL_MAX_UP_M_S = 1.5
Z_VEL_MAX_DN_M_S = 1.0
TILT_MAX_RAD = math.radians(45.0)
THRUST_MIN_NORM = 0.08
THRUST_MAX_NORM = 0.95
VEL_INTEGRAL_LIMIT_M_S2 = 4.0


class PositionController:
    """Cascaded P position / PID velocity control (NWU) to a thrust vector.

    Args:
        gravity_m_s2: the vehicle file's gravity (hover thrust stands for ``g``).
    """

    def __init__(self, gravity_m_s2: float) -> None:
        self._g = float(gravity_m_s2)
        self.reset()

    def reset(self) -> None:
        """Forget the velocity integrator and the previous error."""
        self._vel_int = [0.0, 0.0, 0.0]
        self._prev_vel_err: list[float] | None = None

    def thrust_vector(
        self,
        dt: float,
        pos: list[float],
        vel: list[float],
        target: list[float],
        descent_m_s: float | None,
        hover: float,
    ) -> tuple[float, float, float, float]:
        """(tx, ty, tz, norm): the normalised thrust vector toward ``target`` (NWU, m) from
        ``pos``/``vel``, tilt and magnitude limited, vertical kept first; ``descent_m_s``
        replaces the vertical position loop by a steady descent (landing); ``hover`` is the
        hover thrust fraction."""
        vx_sp = XY_POS_P * (target[0] - pos[0])
        vy_sp = XY_POS_P * (target[1] - pos[1])
        vxy = math.hypot(vx_sp, vy_sp)
        if vxy > XY_VEL_MAX_M_S:
            vx_sp *= XY_VEL_MAX_M_S / vxy
            vy_sp *= XY_VEL_MAX_M_S / vxy
        if descent_m_s is not None:
            vz_sp = -descent_m_s
        else:
            vz_sp = min(max(Z_POS_P * (target[2] - pos[2]), -Z_VEL_MAX_DN_M_S), Z_VEL_MAX_UP_M_S)
        err = [vx_sp - vel[0], vy_sp - vel[1], vz_sp - vel[2]]
        derr = (
            [0.0, 0.0, 0.0]
            if self._prev_vel_err is None or dt <= 0.0
            else [(err[i] - self._prev_vel_err[i]) / dt for i in range(3)]
        )
        self._prev_vel_err = err
        gains_p = (XY_VEL_P, XY_VEL_P, Z_VEL_P)
        gains_i = (XY_VEL_I, XY_VEL_I, Z_VEL_I)
        gains_d = (XY_VEL_D, XY_VEL_D, 0.0)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            vi = self._vel_int[i] + gains_i[i] * err[i] * dt
            self._vel_int[i] = min(max(vi, -VEL_INTEGRAL_LIMIT_M_S2), VEL_INTEGRAL_LIMIT_M_S2)
            acc[i] = gains_p[i] * err[i] + self._vel_int[i] + gains_d[i] * derr[i]
        g = self._g
        # normalised thrust vector: F = m (a + g e_z), thrust fraction = hover * |a + g e_z| / g
        tz = min(max(hover * (acc[2] + g) / g, THRUST_MIN_NORM), THRUST_MAX_NORM)
        tx = hover * acc[0] / g
        ty = hover * acc[1] / g
        txy = math.hypot(tx, ty)
        txy_max = tz * math.tan(TILT_MAX_RAD)
        if txy > txy_max:
            tx *= txy_max / txy
            ty *= txy_max / txy
        norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if norm > THRUST_MAX_NORM:
            # keep the vertical component first
            txy_room = math.sqrt(max(THRUST_MAX_NORM**2 - tz * tz, 0.0))
            if txy > txy_room and txy > 0.0:
                scale = txy_room / math.hypot(tx, ty)
                tx *= scale
                ty *= scale
            norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        return tx, ty, tz, norm

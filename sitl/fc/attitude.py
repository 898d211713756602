"""The attitude loop: PX4's quaternion attitude controller and a rate PID on angular
acceleration, in plain floats (the paper's frames: NWU inertial, FLU body, quaternions w, x,
y, z rotating body vectors into the inertial frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.frames import euler_from_unit_quat

# The rate loop, on angular acceleration (rad/s^2 per rad/s): tuned for the 20 ms motor lag of
# a 0.7 kg quad, close-loop bandwidth about 50 rad/s on roll and pitch.
RATE_P = (38.0, 38.0, 20.0)
RATE_I = (40.0, 40.0, 20.0)
RATE_D = (0.35, 0.35, 0.0)
RATE_D_CUTOFF_HZ = 40.0
RATE_INTEGRAL_LIMIT_RAD_S2 = 30.0
YAW_WEIGHT = 0.4


@dataclass(frozen=True)
class AttitudeTarget:
    """What the attitude loop tracks now (for the ATTITUDE_TARGET echo), MAVLink frames.

    Attributes:
        q_ned_frd: (w, x, y, z) target attitude of FRD in NED.
        rate_frd_rad_s: body-rate setpoint out of the attitude loop, FRD.
        thrust: collective thrust, fraction 0..1 of the maximum.
        type_mask: the setpoint's SET_ATTITUDE_TARGET type_mask (0 for internal targets).
        stamp_s: vehicle time an offboard attitude setpoint no cycle flew yet was taken (PX4
            stamps its ``vehicle_attitude_setpoint`` on receipt); None: the loop's target of
            the cycle just run.
    """

    q_ned_frd: tuple[float, float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    thrust: float
    type_mask: int
    stamp_s: float | None = None


def qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qconj(q: Sequence[float]) -> tuple[float, float, float, float]:
    """Conjugate of a quaternion (w, x, y, z): the inverse rotation of a unit one."""
    return (q[0], -q[1], -q[2], -q[3])


def body_z(q: Sequence[float]) -> tuple[float, float, float]:
    """Third column of the rotation matrix: the body z axis in the inertial frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def quat_between(u: Sequence[float], v: Sequence[float]) -> tuple[float, float, float, float]:
    """The shortest rotation taking unit vector ``u`` onto unit vector ``v``."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if dot < -1.0 + 1e-9:
        # opposite: half a turn about any axis normal to u
        ax = (0.0, -u[2], u[1]) if abs(u[0]) < 0.9 else (-u[1], u[0], 0.0)
        n = math.sqrt(ax[0] ** 2 + ax[1] ** 2 + ax[2] ** 2)
        return (0.0, ax[0] / n, ax[1] / n, ax[2] / n)
    w = 1.0 + dot
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def quat_from_thrust_yaw(
    thrust_nwu: Sequence[float], yaw_rad: float
) -> tuple[float, float, float, float]:
    """Attitude (NWU/FLU) whose body z is along ``thrust_nwu`` and whose heading is ``yaw_rad``."""
    tn = math.sqrt(thrust_nwu[0] ** 2 + thrust_nwu[1] ** 2 + thrust_nwu[2] ** 2)
    zb = (thrust_nwu[0] / tn, thrust_nwu[1] / tn, thrust_nwu[2] / tn)
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    yb = (
        zb[1] * xc[2] - zb[2] * xc[1],
        zb[2] * xc[0] - zb[0] * xc[2],
        zb[0] * xc[1] - zb[1] * xc[0],
    )
    n = math.sqrt(yb[0] ** 2 + yb[1] ** 2 + yb[2] ** 2)
    yb = (yb[0] / n, yb[1] / n, yb[2] / n)
    xb = (
        yb[1] * zb[2] - yb[2] * zb[1],
        yb[2] * zb[0] - yb[0] * zb[2],
        yb[0] * zb[1] - yb[1] * zb[0],
    )
    rot = np.array([[xb[0], yb[0], zb[0]], [xb[1], yb[1], zb[1]], [xb[2], yb[2], zb[2]]])
    return quat_from_rotation(rot)


def quat_from_rotation(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def yaw_of(q: Sequence[float]) -> float:
    """Heading (ZYX yaw, rad) of a unit quaternion (w, x, y, z): the yaw of
    :func:`companion.frames.euler_from_unit_quat`."""
    w, x, y, z = q
    return euler_from_unit_quat(w, x, y, z)[2]


def attitude_rate_setpoint(
    q: Sequence[float],
    q_sp: Sequence[float],
    gains: Sequence[float],
    yaw_weight: float = YAW_WEIGHT,
) -> tuple[float, float, float]:
    """PX4's quaternion attitude controller: body-rate setpoint (rad/s) from the attitude error.

    The tilt error is corrected first (reduced attitude) and the yaw error only with weight
    ``yaw_weight``; the yaw gain is divided by the weight so small yaw errors see ``gains[2]``.
    Frame-agnostic: ``q`` and ``q_sp`` rotate body vectors into the same inertial frame and
    the result is in that body frame (FLU with NWU quaternions).
    """
    ez = body_z(q)
    ez_sp = body_z(q_sp)
    q_red = quat_between(ez, ez_sp)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        # thrust axes opposite: full attitude control gives the right combination anyway
        q_red = tuple(q_sp)
    else:
        q_red = qmul(q_red, q)
    q_mix = qmul(qconj(q_red), q_sp)
    if q_mix[0] < 0.0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    mw = min(max(q_mix[0], -1.0), 1.0)
    mz = min(max(q_mix[3], -1.0), 1.0)
    q_target = qmul(
        q_red,
        (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))),
    )
    qe = qmul(qconj(q), q_target)
    sign = 2.0 if qe[0] >= 0.0 else -2.0
    yaw_gain = gains[2] / yaw_weight if yaw_weight > 1e-4 else gains[2]
    return (sign * qe[1] * gains[0], sign * qe[2] * gains[1], sign * qe[3] * yaw_gain)


class RateController:
    """The rate loop: PID on angular acceleration, then the torque ``I alpha + w x I w``.

    The derivative acts on the measured rate through a first-order low-pass
    (:data:`RATE_D_CUTOFF_HZ`); the integrator is clamped and frozen on the ground.
    """

    def __init__(self, inertia_kg_m2: Sequence[Sequence[float]] | np.ndarray) -> None:
        self._I = tuple(float(v) for v in np.asarray(inertia_kg_m2, dtype=float).ravel())
        self.reset()

    def reset(self) -> None:
        """Forget the integrator and the derivative filter (after a landing, a stale path)."""
        self._rate_int = [0.0, 0.0, 0.0]
        self._rate_d_state = [0.0, 0.0, 0.0]
        self._prev_rate: list[float] | None = None

    def torque_flu_n_m(
        self, dt: float, rate: list[float], rate_sp: list[float], landed: bool
    ) -> tuple[float, float, float]:
        """Body torque (FLU, N m) that drives the measured ``rate`` to ``rate_sp`` (rad/s)
        over a cycle of ``dt`` s."""
        # derivative of the measured rate through a first-order low-pass
        if self._prev_rate is None or dt <= 0.0:
            d_rate = [0.0, 0.0, 0.0]
        else:
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * RATE_D_CUTOFF_HZ))
            d_rate = []
            for i in range(3):
                raw = (rate[i] - self._prev_rate[i]) / dt
                self._rate_d_state[i] += alpha * (raw - self._rate_d_state[i])
                d_rate.append(self._rate_d_state[i])
        self._prev_rate = rate
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            err = rate_sp[i] - rate[i]
            if not landed:
                vi = self._rate_int[i] + RATE_I[i] * err * dt
                self._rate_int[i] = min(
                    max(vi, -RATE_INTEGRAL_LIMIT_RAD_S2), RATE_INTEGRAL_LIMIT_RAD_S2
                )
            acc[i] = RATE_P[i] * err + self._rate_int[i] - RATE_D[i] * d_rate[i]
        i0, i1, i2, i3, i4, i5, i6, i7, i8 = self._I
        wx, wy, wz = rate
        lx = i0 * wx + i1 * wy + i2 * wz
        ly = i3 * wx + i4 * wy + i5 * wz
        lz = i6 * wx + i7 * wy + i8 * wz
        return (
            i0 * acc[0] + i1 * acc[1] + i2 * acc[2] + (wy * lz - wz * ly),
            i3 * acc[0] + i4 * acc[1] + i5 * acc[2] + (wz * lx - wx * lz),
            i6 * acc[0] + i7 * acc[1] + i8 * acc[2] + (wx * ly - wy * lx),
        )

"""The controller's model of the quadcopter, eq (1)-(4) of the paper with DESIGN section 3.

Frames: inertial NWU, body FLU, ZYX Euler angles eta = (phi, theta, psi). Units SI.

- :func:`thrust_direction` is G(eta) of eq (3): the body z axis in NWU.
- :func:`euler_rate_matrix` is Lambda(eta) of eq (4): Omega = Lambda * d(eta)/dt.
- :func:`euler_rate_matrix_dot` is its time derivative along d(eta)/dt.
- :class:`Allocation` holds the matrix A of eq (2) mapping (w1^2..w4^2) to (U1, U2, U3, U0)
  for a :class:`~companion.vehicle.Vehicle`, and its saturating inverse.
- :func:`rotational_acceleration` solves eq (1) (rotation) for dOmega/dt.
- :func:`drag_force_nwu` is F_res of eq (8) evaluated per body axis and returned in NWU.

The hot paths (:meth:`Allocation.solve`) use plain floats: numpy costs about a microsecond
per call on arrays this small, and the controller update has a budget of 50 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.errors import CompanionError
from companion.frames import rotation_from_euler
from companion.state import VehicleState
from companion.vehicle import Vehicle

_PITCH_LIMIT_RAD = 1.5
"""|theta| above which Lambda is treated as singular (gimbal lock at pi/2)."""


_NONE_SATURATED = (False, False, False, False)
AXIS_SHORTFALL_FRACTION = 1e-3
"""An axis of the wrench counts as saturated when what the motors give falls short of the
request by more than this fraction of the axis' whole authority (every motor's full speed
range): well above rounding, well below anything a pilot would notice."""


class ModelError(CompanionError, ValueError):
    """The model cannot be evaluated (singular Euler rates, singular allocation)."""


def thrust_direction(euler_rad: np.ndarray) -> np.ndarray:
    """G(eta), eq (3): the unit body z axis expressed in NWU."""
    phi, theta, psi = euler_rad
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct])


def euler_rate_matrix(euler_rad: np.ndarray) -> np.ndarray:
    """Lambda(eta), eq (4): body rates Omega_FLU = Lambda @ (dphi, dtheta, dpsi)."""
    phi, theta, _ = euler_rad
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def euler_rate_matrix_dot(euler_rad: np.ndarray, euler_rate_rad_s: np.ndarray) -> np.ndarray:
    """d Lambda / dt for Euler angles ``euler_rad`` moving at ``euler_rate_rad_s``."""
    phi, theta, _ = euler_rad
    dphi, dtheta, _ = euler_rate_rad_s
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [0.0, 0.0, -ct * dtheta],
            [0.0, -sf * dphi, cf * ct * dphi - sf * st * dtheta],
            [0.0, -cf * dphi, -sf * ct * dphi - cf * st * dtheta],
        ]
    )


def euler_rates_from_body_rates(euler_rad: np.ndarray, rate_flu_rad_s: np.ndarray) -> np.ndarray:
    """d(eta)/dt = Lambda(eta)^-1 Omega (eq 1, kinematics); raises near gimbal lock."""
    phi, theta, _ = (float(v) for v in euler_rad)
    if abs(theta) > _PITCH_LIMIT_RAD:
        raise ModelError(f"pitch {theta:.3f} rad is too close to the Euler singularity")
    p, q, r = (float(v) for v in rate_flu_rad_s)
    trig = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta))
    return np.array(euler_rates(trig, (p, q, r)))


Trig = tuple[float, float, float, float]
"""(cos phi, sin phi, cos theta, sin theta) of an attitude: what Lambda(eta) depends on."""
Vec3 = tuple[float, float, float]


def euler_rates(trig: Trig, rate_flu_rad_s: Vec3) -> Vec3:
    """d(eta)/dt = Lambda(eta)^-1 Omega, eq (4) inverted, in plain floats (the control
    laws, every period; no gimbal-lock check: the laws cap the tilt they ask for)."""
    cf, sf, ct, st = trig
    p, q, r = rate_flu_rad_s
    sq_cr = sf * q + cf * r
    return (p + sq_cr * (st / ct), cf * q - sf * r, sq_cr / ct)


def body_rates(trig: Trig, euler_rate_rad_s: Vec3) -> Vec3:
    """Omega = Lambda(eta) d(eta)/dt, eq (4), in plain floats."""
    cf, sf, ct, st = trig
    dphi, dtheta, dpsi = euler_rate_rad_s
    return (dphi - st * dpsi, cf * dtheta + sf * ct * dpsi, -sf * dtheta + cf * ct * dpsi)


def rotor_momentum_flu(vehicle: Vehicle, omega_rad_s: np.ndarray) -> np.ndarray:
    """h = (0, 0, Im * sum(s_i * w_i)): the rotors' angular momentum, body FLU (DESIGN 3)."""
    return np.array(
        [0.0, 0.0, vehicle.motor_inertia_kg_m2 * float(np.dot(vehicle.spin_signs, omega_rad_s))]
    )


def rotational_acceleration(
    inertia_kg_m2: np.ndarray,
    rate_flu_rad_s: np.ndarray,
    torque_flu_n_m: np.ndarray,
    rotor_momentum_flu: np.ndarray | None = None,
) -> np.ndarray:
    """dOmega/dt from eq (1): I dOmega + Omega x I Omega + Omega x h = U_rot."""
    omega = np.asarray(rate_flu_rad_s, dtype=float)
    h = np.zeros(3) if rotor_momentum_flu is None else rotor_momentum_flu
    rhs = torque_flu_n_m - np.cross(omega, inertia_kg_m2 @ omega) - np.cross(omega, h)
    return np.linalg.solve(inertia_kg_m2, rhs)


def drag_force_nwu(
    drag_coefficient_n_s2_m2: np.ndarray, euler_rad: np.ndarray, air_vel_nwu_m_s: np.ndarray
) -> np.ndarray:
    """F_res of eq (8): k_res * Va^2 * sign(Va) per body FLU axis, returned in NWU.

    ``air_vel_nwu_m_s`` is the vehicle's velocity relative to the air (the controller, which
    does not know the wind, passes its ground velocity).
    """
    rot = rotation_from_euler(euler_rad)
    va_flu = rot.T @ np.asarray(air_vel_nwu_m_s, dtype=float)
    return rot @ (np.asarray(drag_coefficient_n_s2_m2) * va_flu * np.abs(va_flu))


def state_kinematics(
    state: VehicleState, drag_coefficient_n_s2_m2: tuple[float, float, float]
) -> tuple[float, ...]:
    """The state as plain floats with what every law and the identifier derive from it.

    Returns the 22-tuple (px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r, cos phi, sin phi,
    cos theta, sin theta, R02, R12, R22, Fx, Fy, Fz): position and velocity NWU, ZYX Euler
    angles, body rates FLU, the thrust axis G(eta) (the third column of R), and F_res of
    eq (8) in NWU for the drag coefficients given (per body axis, on the ground velocity).
    Computed once per control period and shared by the identifier and the law (a hot path,
    plain floats).
    """
    px, py, pz = state.pos_nwu_m.tolist()
    vx, vy, vz = state.vel_nwu_m_s.tolist()
    phi, theta, psi = state.euler_rad.tolist()
    p, q, r = state.rate_flu_rad_s.tolist()
    cos, sin = math.cos, math.sin
    cf, sf = cos(phi), sin(phi)
    ct, st = cos(theta), sin(theta)
    cp, sp = cos(psi), sin(psi)
    r00, r01, r02 = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    r10, r11, r12 = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    r20, r21, r22 = -st, sf * ct, cf * ct
    kx, ky, kz = drag_coefficient_n_s2_m2
    bx = r00 * vx + r10 * vy + r20 * vz
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    fbx, fby, fbz = kx * bx * abs(bx), ky * by * abs(by), kz * bz * abs(bz)
    return (
        px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r, cf, sf, ct, st, r02, r12, r22,
        r00 * fbx + r01 * fby + r02 * fbz,
        r10 * fbx + r11 * fby + r12 * fbz,
        r20 * fbx + r21 * fby + r22 * fbz,
    )  # fmt: skip


def allocation_matrix(vehicle: Vehicle) -> np.ndarray:
    """A of eq (2): (U1, U2, U3, U0) = A @ (w1^2, ..., w4^2), rows torque x, y, z, thrust.

    U1 = k2 * sum(w^2 y_i), U2 = -k2 * sum(w^2 x_i), U3 = -k1 * sum(s_i w^2) (a ccw rotor,
    s_i = +1, pushes the body clockwise), U0 = k2 * sum(w^2), positions FLU from the CoM.
    """
    pos = vehicle.motor_positions_flu_m
    k1, k2 = vehicle.k1_n_m_s2, vehicle.k2_n_s2
    return np.array(
        [
            k2 * pos[:, 1],
            -k2 * pos[:, 0],
            -k1 * vehicle.spin_signs,
            k2 * np.ones(4),
        ]
    )


@dataclass(slots=True)
class AllocationResult:
    """What the motors can give for a requested (U1, U2, U3, U0).

    A value type (see :mod:`companion.state`), made by :meth:`Allocation.solve` each period.

    Attributes:
        omega_sq_rad2_s2: (4,) squared motor speeds after clipping, motor order.
        wrench: (4,) (U1, U2, U3, U0) these speeds give (N*m, N*m, N*m, N).
        saturated: (4,) True for a motor held at a speed limit because the request was
            outside what the motors can give.
        saturated_axes: (4,) True for an axis of the wrench, (U1, U2, U3, U0) = (roll,
            pitch, yaw, thrust), the motors could not deliver (see
            :data:`AXIS_SHORTFALL_FRACTION`).
    """

    omega_sq_rad2_s2: tuple[float, float, float, float]
    wrench: tuple[float, float, float, float]
    saturated: tuple[bool, bool, bool, bool]
    saturated_axes: tuple[bool, bool, bool, bool] = _NONE_SATURATED


def _scale_interval(
    base: list[float], direction: list[float], lo: float, hi: float
) -> tuple[float, float]:
    """The interval of s for which lo <= base_i + s * direction_i <= hi for every i."""
    s_lo, s_hi = -math.inf, math.inf
    for b, d in zip(base, direction, strict=True):
        if abs(d) < 1e-300:
            if b < lo - 1e-9 or b > hi + 1e-9:
                return 1.0, 0.0  # empty
            continue
        a1, a2 = (lo - b) / d, (hi - b) / d
        if a1 > a2:
            a1, a2 = a2, a1
        s_lo, s_hi = max(s_lo, a1), min(s_hi, a2)
    return s_lo, s_hi


class Allocation:
    """Eq (2) for one vehicle and its inverse that respects the motors' speed limits.

    When the requested wrench needs a motor outside [omega_min^2, omega_max^2], the inverse
    keeps the collective thrust and the roll/pitch torques and gives up yaw torque first
    (the largest fraction of U3 that fits); if that is not enough it scales roll/pitch as
    well; a thrust the motors cannot give at all is clipped per motor.
    """

    def __init__(self, vehicle: Vehicle) -> None:
        self.matrix = allocation_matrix(vehicle)
        if abs(np.linalg.det(self.matrix)) < 1e-300 or np.linalg.cond(self.matrix) > 1e12:
            raise ModelError("the allocation matrix of eq (2) is singular for this vehicle")
        self.inverse = np.linalg.inv(self.matrix)
        self.omega_sq_min = vehicle.omega_min_rad_s**2
        self.omega_sq_max = vehicle.omega_max_rad_s**2
        self.k2_n_s2 = vehicle.k2_n_s2
        self._a = [[float(v) for v in row] for row in self.matrix]
        self._inv_cols = [[float(self.inverse[i, j]) for i in range(4)] for j in range(4)]
        # the columns in one flat tuple (column j, row i at 4 j + i), unpacked at once
        self._inv_flat = tuple(v for col in self._inv_cols for v in col)
        span = self.omega_sq_max - self.omega_sq_min
        self._axis_tolerance = tuple(
            AXIS_SHORTFALL_FRACTION * span * sum(abs(v) for v in row) for row in self._a
        )

    def forward(self, omega_sq_rad2_s2: np.ndarray) -> np.ndarray:
        """(U1, U2, U3, U0) for the given squared motor speeds."""
        return self.matrix @ np.asarray(omega_sq_rad2_s2, dtype=float)

    def solve(self, u1: float, u2: float, u3: float, u0: float) -> AllocationResult:
        """Squared motor speeds for (U1, U2, U3, U0), with the saturation policy above."""
        lo, hi = self.omega_sq_min, self.omega_sq_max
        (a00, a01, a02, a03, a10, a11, a12, a13,
         a20, a21, a22, a23, a30, a31, a32, a33) = self._inv_flat  # fmt: skip
        t0, t1, t2, t3 = a30 * u0, a31 * u0, a32 * u0, a33 * u0
        r0 = a00 * u1 + a10 * u2
        r1 = a01 * u1 + a11 * u2
        r2 = a02 * u1 + a12 * u2
        r3 = a03 * u1 + a13 * u2
        y0, y1, y2, y3 = a20 * u3, a21 * u3, a22 * u3, a23 * u3
        w0, w1, w2, w3 = t0 + r0 + y0, t1 + r1 + y1, t2 + r2 + y2, t3 + r3 + y3
        if (
            lo <= w0 <= hi and lo <= w1 <= hi and lo <= w2 <= hi and lo <= w3 <= hi
        ):  # the common case: no motor at a limit
            return AllocationResult(
                (w0, w1, w2, w3), (u1, u2, u3, u0), _NONE_SATURATED, _NONE_SATURATED
            )
        thrust = [t0, t1, t2, t3]
        rp = [r0, r1, r2, r3]
        yaw = [y0, y1, y2, y3]
        base = [thrust[i] + rp[i] for i in range(4)]
        s_lo, s_hi = _scale_interval(base, yaw, lo, hi)
        if s_lo <= s_hi and s_hi >= 0.0 and s_lo <= 1.0:
            s = min(1.0, s_hi)
            s = max(s, max(s_lo, 0.0))
            w = [base[i] + s * yaw[i] for i in range(4)]
        else:
            r_lo, r_hi = _scale_interval(thrust, rp, lo, hi)
            if r_lo <= r_hi and r_hi >= 0.0 and r_lo <= 1.0:
                r = max(min(1.0, r_hi), max(r_lo, 0.0))
                w = [thrust[i] + r * rp[i] for i in range(4)]
            else:
                w = thrust
        w = [min(max(x, lo), hi) for x in w]
        tol = 1e-9 * hi
        sat = tuple(x <= lo + tol or x >= hi - tol for x in w)
        a = self._a
        wrench = tuple(
            a[r][0] * w[0] + a[r][1] * w[1] + a[r][2] * w[2] + a[r][3] * w[3] for r in range(4)
        )
        axes = tuple(
            abs(got - want) > tol
            for got, want, tol in zip(wrench, (u1, u2, u3, u0), self._axis_tolerance, strict=True)
        )
        return AllocationResult(tuple(w), wrench, sat, axes)

"""Inverse dynamics, eq (9)-(13) of the paper as corrected in DESIGN section 3.

Outer loop (eq 9-10, 12): the desired acceleration ddX* = ddX_tr - C1 (X - X_tr) - C2 (dX - dX_tr)
gives the force the rotors must produce, A = M ddX* + F_res + (0, 0, M g) (NWU), hence the
desired tilt

    theta~ = atan((Ax cos psi + Ay sin psi) / Az)
    phi~   = atan((Ax sin psi - Ay cos psi) cos theta~ / Az)

with psi = psi_tr, and the collective thrust U0 = Az / (cos phi cos theta) at the measured
attitude. The first and second time derivatives of (phi~, theta~) come from the reference's
jerk and snap (M * jerk, M * snap as the derivatives of A), propagated exactly through the
two arctangents with second-order Taylor jets.

Inner loop (eq 11, 13): ddeta* = ddeta~ - C3 (eta - eta~) - C4 (deta - deta~) and the torque
U_rot = I (Lambda ddeta* + dLambda deta) + Omega x (I Omega) + Omega x h with the measured
Omega = Lambda deta (so that on its own model the closed loop is exactly the linear error
dynamics of eq 9 and 11). h is the rotors' momentum from the speeds commanded last.

The wrench goes through the saturating inverse of eq (2) (:class:`companion.model.Allocation`).
All of :meth:`InverseDynamicsController.update` is written in plain floats for speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control import (
    ControlOutput,
    ParameterEstimate,
    TrajectoryPoint,
    make_control_output,
    reference_floats,
)
from companion.model import Allocation, AllocationResult
from companion.state import VehicleState
from companion.vehicle import Vehicle

_TWO_PI = 2.0 * math.pi
_MIN_VERTICAL_FORCE_N = 1e-3
_MAX_TILT_RAD = 1.2
"""The tilt the outer loop may ask for, and where U0's 1/(cos phi cos theta) is capped."""


@dataclass(frozen=True)
class InverseDynamicsGains:
    """Feedback coefficients of eq (9) and (11).

    C1 = diag(wp^2) and C2 = diag(2 zeta_p wp) per NWU axis; C3 = wa^2 and C4 = 2 zeta_a wa
    for the three Euler angles. The defaults put the attitude loop an order of magnitude
    above the position loop and below what the motors' lag (about 20 ms) allows.
    """

    position_rad_s: tuple[float, float, float] = (2.5, 2.5, 3.5)
    position_damping: float = 1.0
    attitude_rad_s: float = 16.0
    attitude_damping: float = 0.9

    @property
    def c1(self) -> tuple[float, float, float]:
        """Position stiffness per axis, 1/s^2."""
        return tuple(w * w for w in self.position_rad_s)  # type: ignore[return-value]

    @property
    def c2(self) -> tuple[float, float, float]:
        """Velocity damping per axis, 1/s."""
        return tuple(2.0 * self.position_damping * w for w in self.position_rad_s)  # type: ignore[return-value]

    @property
    def c3(self) -> float:
        """Attitude stiffness, 1/s^2."""
        return self.attitude_rad_s**2

    @property
    def c4(self) -> float:
        """Attitude damping, 1/s."""
        return 2.0 * self.attitude_damping * self.attitude_rad_s


def _wrap(angle: float) -> float:
    return (angle + math.pi) % _TWO_PI - math.pi


def _atan_jet(x: float, dx: float, ddx: float) -> tuple[float, float, float]:
    d = 1.0 / (1.0 + x * x)
    return math.atan(x), dx * d, ddx * d - 2.0 * x * dx * dx * d * d


def _div_jet(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    q = a[0] / b[0]
    dq = (a[1] - q * b[1]) / b[0]
    return q, dq, (a[2] - 2.0 * dq * b[1] - q * b[2]) / b[0]


def _mul_jet(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    return a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2]


def desired_tilt_jets(
    force: tuple[float, float, float],
    dforce: tuple[float, float, float],
    ddforce: tuple[float, float, float],
    psi: tuple[float, float, float],
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(phi~, theta~) of eq (10, corrected) and their first two time derivatives.

    ``force`` is A (NWU, N) with its derivatives; ``psi`` is (psi, dpsi, ddpsi).
    """
    # the jets of _mul_jet, _div_jet and _atan_jet written out in plain floats (a hot path),
    # operation for operation
    p0, p1, p2 = psi
    cp, sp = math.cos(p0), math.sin(p0)
    c0, c1, c2 = cp, -sp * p1, -cp * p1**2 - sp * p2
    s0, s1, s2 = sp, cp * p1, -sp * p1**2 + cp * p2
    x0, x1, x2 = force[0], dforce[0], ddforce[0]
    y0, y1, y2 = force[1], dforce[1], ddforce[1]
    z0, z1, z2 = max(force[2], _MIN_VERTICAL_FORCE_N), dforce[2], ddforce[2]
    # num_t = ax c + ay s, num_f0 = ax s - ay c
    n0 = x0 * c0 + y0 * s0
    n1 = (x1 * c0 + x0 * c1) + (y1 * s0 + y0 * s1)
    n2 = (x2 * c0 + 2.0 * x1 * c1 + x0 * c2) + (y2 * s0 + 2.0 * y1 * s1 + y0 * s2)
    f0 = x0 * s0 - y0 * c0
    f1 = (x1 * s0 + x0 * s1) - (y1 * c0 + y0 * c1)
    f2 = (x2 * s0 + 2.0 * x1 * s1 + x0 * s2) - (y2 * c0 + 2.0 * y1 * c1 + y0 * c2)
    # theta = atan(num_t / az)
    q = n0 / z0
    dq = (n1 - q * z1) / z0
    ddq = (n2 - 2.0 * dq * z1 - q * z2) / z0
    d = 1.0 / (1.0 + q * q)
    t0, t1, t2 = math.atan(q), dq * d, ddq * d - 2.0 * q * dq * dq * d * d
    ct = math.cos(t0)
    st = math.sin(t0)
    k0, k1, k2 = ct, -st * t1, -ct * t1**2 - st * t2
    # phi = atan(num_f0 cos(theta) / az)
    m0, m1, m2 = f0 * k0, f1 * k0 + f0 * k1, f2 * k0 + 2.0 * f1 * k1 + f0 * k2
    q = m0 / z0
    dq = (m1 - q * z1) / z0
    ddq = (m2 - 2.0 * dq * z1 - q * z2) / z0
    d = 1.0 / (1.0 + q * q)
    return (math.atan(q), dq * d, ddq * d - 2.0 * q * dq * dq * d * d), (t0, t1, t2)


class InverseDynamicsController:
    """Eq (9)-(13) on a nominal vehicle; implements :class:`companion.control.Controller`.

    Args:
        nominal: the belief: mass, inertia, geometry, k1, k2, motor inertia and limits, drag.
        gains: C1..C4.
        use_drag: include the nominal F_res (eq 8, evaluated on the ground velocity; the
            wind is unknown) in the force A.
    """

    def __init__(
        self,
        nominal: Vehicle,
        gains: InverseDynamicsGains | None = None,
        *,
        use_drag: bool = True,
    ) -> None:
        self.nominal = nominal
        self.gains = gains or InverseDynamicsGains()
        self.allocation = Allocation(nominal)
        self._g = float(nominal.gravity_m_s2)
        self._drag = (
            tuple(float(v) for v in nominal.drag_coefficient_n_s2_m2)
            if use_drag
            else (0.0, 0.0, 0.0)
        )
        self._im = float(nominal.motor_inertia_kg_m2)
        self._spin = tuple(float(s) for s in nominal.spin_signs)
        self._k2 = float(nominal.k2_n_s2)
        self._c1 = self.gains.c1
        self._c2 = self.gains.c2
        self._c3 = self.gains.c3
        self._c4 = self.gains.c4
        self.set_parameters(nominal.mass_kg, nominal.inertia_kg_m2)
        hover = math.sqrt(nominal.mass_kg * self._g / (4.0 * self._k2))
        self.omega_rad_s = [hover] * 4
        self.last_allocation: AllocationResult | None = None

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Fly on another mass and inertia tensor from now on (the adaptive variant's hook)."""
        self._mass = float(mass_kg)
        self._inertia = np.array(inertia_kg_m2, dtype=float)
        self._I = tuple(map(tuple, self._inertia.tolist()))

    def estimate(self) -> ParameterEstimate:
        """The mass and inertia this controller flies on."""
        return ParameterEstimate(mass_kg=self._mass, inertia_kg_m2=self._inertia.copy())

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Eq (9)-(13) and the saturating inverse of eq (2) for one control period."""
        M, g = self._mass, self._g
        c1, c2, c3, c4 = self._c1, self._c2, self._c3, self._c4
        px, py, pz = state.pos_nwu_m.tolist()
        vx, vy, vz = state.vel_nwu_m_s.tolist()
        phi, theta, psi = state.euler_rad.tolist()
        p, q, r = state.rate_flu_rad_s.tolist()
        rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, jx, jy, jz, sx, sy, sz = reference_floats(ref)

        # eq (9)
        ddx = rax - c1[0] * (px - rx) - c2[0] * (vx - rvx)
        ddy = ray - c1[1] * (py - ry) - c2[1] * (vy - rvy)
        ddz = raz - c1[2] * (pz - rz) - c2[2] * (vz - rvz)

        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        # F_res of eq (8): per body axis on the ground velocity, rotated back to NWU.
        kx, ky, kz = self._drag
        r00, r01, r02 = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
        r10, r11, r12 = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
        r20, r21, r22 = -st, sf * ct, cf * ct
        bx = r00 * vx + r10 * vy + r20 * vz
        by = r01 * vx + r11 * vy + r21 * vz
        bz = r02 * vx + r12 * vy + r22 * vz
        fbx, fby, fbz = kx * bx * abs(bx), ky * by * abs(by), kz * bz * abs(bz)
        fx = r00 * fbx + r01 * fby + r02 * fbz
        fy = r10 * fbx + r11 * fby + r12 * fbz
        fz = r20 * fbx + r21 * fby + r22 * fbz

        ax, ay, az = M * ddx + fx, M * ddy + fy, M * ddz + fz + M * g
        # Keep the request within a tilt the outer loop is allowed to ask for.
        az = max(az, _MIN_VERTICAL_FORCE_N)
        horiz = math.hypot(ax, ay)
        max_h = az * math.tan(_MAX_TILT_RAD)
        if horiz > max_h:
            ax, ay = ax * max_h / horiz, ay * max_h / horiz

        # eq (10) with derivatives from the reference's jerk and snap
        phi_j, theta_j = desired_tilt_jets(
            (ax, ay, az),
            (M * jx, M * jy, M * jz),
            (M * sx, M * sy, M * sz),
            (ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2),
        )

        # eq (12), corrected: the measured attitude's cos(phi) cos(theta)
        tilt_cos = max(cf * ct, math.cos(_MAX_TILT_RAD))
        u0 = az / tilt_cos

        # measured Euler rates, deta = Lambda^-1 Omega
        tt = st / ct
        dphi = p + (sf * q + cf * r) * tt
        dtheta = cf * q - sf * r
        dpsi = (sf * q + cf * r) / ct

        # eq (11)
        ddphi = phi_j[2] - c3 * (phi - phi_j[0]) - c4 * (dphi - phi_j[1])
        ddtheta = theta_j[2] - c3 * (theta - theta_j[0]) - c4 * (dtheta - theta_j[1])
        ddpsi = (
            ref.yaw_acc_rad_s2 - c3 * _wrap(psi - ref.yaw_rad) - c4 * (dpsi - ref.yaw_rate_rad_s)
        )

        # dOmega* = Lambda ddeta* + dLambda deta
        aw0 = ddphi - st * ddpsi - ct * dtheta * dpsi
        aw1 = (
            cf * ddtheta
            + sf * ct * ddpsi
            - sf * dphi * dtheta
            + (cf * ct * dphi - sf * st * dtheta) * dpsi
        )
        aw2 = (
            -sf * ddtheta
            + cf * ct * ddpsi
            - cf * dphi * dtheta
            + (-sf * ct * dphi - cf * st * dtheta) * dpsi
        )

        # eq (13): I dOmega* + Omega x (I Omega) + Omega x h
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._I
        lx = i00 * p + i01 * q + i02 * r
        ly = i10 * p + i11 * q + i12 * r
        lz = i20 * p + i21 * q + i22 * r
        om = self.omega_rad_s
        sp_ = self._spin
        hz = self._im * (sp_[0] * om[0] + sp_[1] * om[1] + sp_[2] * om[2] + sp_[3] * om[3])
        lz_h = lz + hz
        u1 = i00 * aw0 + i01 * aw1 + i02 * aw2 + (q * lz_h - r * ly)
        u2 = i10 * aw0 + i11 * aw1 + i12 * aw2 + (r * lx - p * lz_h)
        u3 = i20 * aw0 + i21 * aw1 + i22 * aw2 + (p * ly - q * lx)

        alloc = self.allocation.solve(u1, u2, u3, u0)
        self.last_allocation = alloc
        w2 = alloc.omega_sq_rad2_s2
        self.omega_rad_s = [math.sqrt(x) for x in w2]
        k2 = self._k2
        wr = alloc.wrench

        # attitude target for the attitude path: quaternion of (phi~, theta~, psi_tr)
        hf, ht, hp = 0.5 * phi_j[0], 0.5 * theta_j[0], 0.5 * ref.yaw_rad
        chf, shf = math.cos(hf), math.sin(hf)
        cht, sht = math.cos(ht), math.sin(ht)
        chp, shp = math.cos(hp), math.sin(hp)
        quat = (
            chf * cht * chp + shf * sht * shp,
            shf * cht * chp - chf * sht * shp,
            chf * sht * chp + shf * cht * shp,
            chf * cht * shp - shf * sht * chp,
        )
        # desired body rates Lambda(eta~) deta~
        cft, sft = math.cos(phi_j[0]), math.sin(phi_j[0])
        ctt, stt = math.cos(theta_j[0]), math.sin(theta_j[0])
        dyaw = ref.yaw_rate_rad_s
        rate_t = (
            phi_j[1] - stt * dyaw,
            cft * theta_j[1] + sft * ctt * dyaw,
            -sft * theta_j[1] + cft * ctt * dyaw,
        )
        return make_control_output(
            state.t_s,
            wr[:3],
            wr[3],
            (k2 * w2[0], k2 * w2[1], k2 * w2[2], k2 * w2[3]),
            alloc.saturated,
            quat,
            rate_t,
        )

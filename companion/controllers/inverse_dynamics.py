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
    _SATURATION_FLAGS,
    ControlOutput,
    ParameterEstimate,
    TrajectoryPoint,
    reference_floats,
)
from companion.model import Allocation, AllocationResult, state_kinematics
from companion.state import VehicleState
from companion.vehicle import Vehicle

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_MIN_VERTICAL_FORCE_N = 1e-3
_MAX_TILT_RAD = 1.2
"""The tilt the outer loop may ask for, and where U0's 1/(cos phi cos theta) is capped."""
_TAN_MAX_TILT = math.tan(_MAX_TILT_RAD)
_COS_MAX_TILT = math.cos(_MAX_TILT_RAD)
_array = np.array
_new = object.__new__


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
        self._I_flat = tuple(self._inertia.ravel().tolist())

    def estimate(self) -> ParameterEstimate:
        """The mass and inertia this controller flies on."""
        return ParameterEstimate(mass_kg=self._mass, inertia_kg_m2=self._inertia.copy())

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Eq (9)-(13) and the saturating inverse of eq (2) for one control period."""
        return self.update_kinematics(state, ref, state_kinematics(state, self._drag))

    @property
    def drag_coefficients(self) -> tuple[float, float, float]:
        """The F_res coefficients (N s^2/m^2, body FLU) the law uses; zero without drag."""
        return self._drag

    def update_kinematics(
        self, state: VehicleState, ref: TrajectoryPoint, kin: tuple[float, ...]
    ) -> ControlOutput:
        """:meth:`update` with ``kin`` = :func:`companion.model.state_kinematics` of
        ``state`` on :attr:`drag_coefficients`, computed once by the caller (the adaptive
        wrapper shares it with the identifier)."""
        # plain floats and locals throughout: the budget of the whole update is 50 us
        M, g = self._mass, self._g
        c1, c2, c3, c4 = self._c1, self._c2, self._c3, self._c4
        (px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r,
         cf, sf, ct, st, _, _, _, fx, fy, fz) = kin  # fmt: skip
        flat = ref.__dict__.get("_flat")
        rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, jx, jy, jz, sx, sy, sz = (
            flat.tolist() if flat is not None else reference_floats(ref)
        )
        yaw, dyaw, ddyaw = ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2
        cos, sin, atan = math.cos, math.sin, math.atan

        # eq (9); F_res of eq (8) comes with kin
        ddx = rax - c1[0] * (px - rx) - c2[0] * (vx - rvx)
        ddy = ray - c1[1] * (py - ry) - c2[1] * (vy - rvy)
        ddz = raz - c1[2] * (pz - rz) - c2[2] * (vz - rvz)

        ax, ay, az = M * ddx + fx, M * ddy + fy, M * ddz + fz + M * g
        # Keep the request within a tilt the outer loop is allowed to ask for.
        if az < _MIN_VERTICAL_FORCE_N:
            az = _MIN_VERTICAL_FORCE_N
        horiz = math.hypot(ax, ay)
        max_h = az * _TAN_MAX_TILT
        if horiz > max_h:
            ax, ay = ax * max_h / horiz, ay * max_h / horiz

        # eq (10) with derivatives from the reference's jerk and snap: desired_tilt_jets
        # written out (operation for operation) with A's jets (M jerk, M snap), keeping
        # the trigonometry of the desired angles for the targets below
        cp, sp = cos(yaw), sin(yaw)
        c0_, c1_, c2_ = cp, -sp * dyaw, -cp * dyaw**2 - sp * ddyaw
        s0_, s1_, s2_ = sp, cp * dyaw, -sp * dyaw**2 + cp * ddyaw
        x1, x2 = M * jx, M * sx
        y1, y2 = M * jy, M * sy
        z0, z1, z2 = az, M * jz, M * sz
        n0 = ax * c0_ + ay * s0_
        n1 = (x1 * c0_ + ax * c1_) + (y1 * s0_ + ay * s1_)
        n2 = (x2 * c0_ + 2.0 * x1 * c1_ + ax * c2_) + (y2 * s0_ + 2.0 * y1 * s1_ + ay * s2_)
        f0 = ax * s0_ - ay * c0_
        f1 = (x1 * s0_ + ax * s1_) - (y1 * c0_ + ay * c1_)
        f2 = (x2 * s0_ + 2.0 * x1 * s1_ + ax * s2_) - (y2 * c0_ + 2.0 * y1 * c1_ + ay * c2_)
        qq = n0 / z0
        dq = (n1 - qq * z1) / z0
        ddq = (n2 - 2.0 * dq * z1 - qq * z2) / z0
        d = 1.0 / (1.0 + qq * qq)
        th0, th1, th2 = atan(qq), dq * d, ddq * d - 2.0 * qq * dq * dq * d * d
        ctt, stt = cos(th0), sin(th0)
        k0, k1, k2_ = ctt, -stt * th1, -ctt * th1**2 - stt * th2
        m0, m1, m2 = f0 * k0, f1 * k0 + f0 * k1, f2 * k0 + 2.0 * f1 * k1 + f0 * k2_
        qq = m0 / z0
        dq = (m1 - qq * z1) / z0
        ddq = (m2 - 2.0 * dq * z1 - qq * z2) / z0
        d = 1.0 / (1.0 + qq * qq)
        ph0, ph1, ph2 = atan(qq), dq * d, ddq * d - 2.0 * qq * dq * dq * d * d

        # eq (12), corrected: the measured attitude's cos(phi) cos(theta)
        tilt_cos = cf * ct
        if tilt_cos < _COS_MAX_TILT:
            tilt_cos = _COS_MAX_TILT
        u0 = az / tilt_cos

        # measured Euler rates, deta = Lambda^-1 Omega
        tt = st / ct
        sq_cr = sf * q + cf * r
        dphi = p + sq_cr * tt
        dtheta = cf * q - sf * r
        dpsi = sq_cr / ct

        # eq (11)
        ddphi = ph2 - c3 * (phi - ph0) - c4 * (dphi - ph1)
        ddtheta = th2 - c3 * (theta - th0) - c4 * (dtheta - th1)
        ddpsi = ddyaw - c3 * ((psi - yaw + _PI) % _TWO_PI - _PI) - c4 * (dpsi - dyaw)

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
        i00, i01, i02, i10, i11, i12, i20, i21, i22 = self._I_flat
        lx = i00 * p + i01 * q + i02 * r
        ly = i10 * p + i11 * q + i12 * r
        lz = i20 * p + i21 * q + i22 * r
        o0, o1, o2, o3 = self.omega_rad_s
        s0, s1, s2, s3 = self._spin
        hz = self._im * (s0 * o0 + s1 * o1 + s2 * o2 + s3 * o3)
        lz_h = lz + hz
        u1 = i00 * aw0 + i01 * aw1 + i02 * aw2 + (q * lz_h - r * ly)
        u2 = i10 * aw0 + i11 * aw1 + i12 * aw2 + (r * lx - p * lz_h)
        u3 = i20 * aw0 + i21 * aw1 + i22 * aw2 + (p * ly - q * lx)

        alloc = self.allocation.solve(u1, u2, u3, u0)
        self.last_allocation = alloc
        d = alloc.__dict__
        w0, w1, w2, w3 = d["omega_sq_rad2_s2"]
        sqrt = math.sqrt
        self.omega_rad_s = [sqrt(w0), sqrt(w1), sqrt(w2), sqrt(w3)]
        k2 = self._k2
        wr0, wr1, wr2, wr3 = d["wrench"]

        # attitude target for the attitude path: quaternion of (phi~, theta~, psi_tr)
        hf, ht, hp = 0.5 * ph0, 0.5 * th0, 0.5 * yaw
        chf, shf = cos(hf), sin(hf)
        cht, sht = cos(ht), sin(ht)
        chp, shp = cos(hp), sin(hp)
        # desired body rates Lambda(eta~) deta~
        cft, sft = cos(ph0), sin(ph0)
        # the ControlOutput of make_control_output, built here (a hot path)
        flat = _array(
            (
                wr0, wr1, wr2,
                k2 * w0, k2 * w1, k2 * w2, k2 * w3,
                chf * cht * chp + shf * sht * shp,
                shf * cht * chp - chf * sht * shp,
                chf * sht * chp + shf * cht * shp,
                chf * cht * shp - shf * sht * chp,
                ph1 - stt * dyaw,
                cft * th1 + sft * ctt * dyaw,
                -sft * th1 + cft * ctt * dyaw,
            )
        )  # fmt: skip
        out = _new(ControlOutput)
        od = out.__dict__
        od["t_s"] = state.t_s
        od["torque_flu_n_m"] = flat[0:3]
        od["thrust_n"] = wr3
        od["motor_thrust_n"] = flat[3:7]
        od["saturated"] = _SATURATION_FLAGS[d["saturated"]]
        od["saturated_axes"] = _SATURATION_FLAGS[d["saturated_axes"]]
        od["attitude_target_nwu_flu"] = flat[7:11]
        od["rate_target_flu_rad_s"] = flat[11:14]
        return out

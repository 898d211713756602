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
Each equation is one function of :mod:`companion.controllers.laws` (eq 4's kinematics are in
:mod:`companion.model`); :meth:`InverseDynamicsController.update` composes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control import ControlOutput, FixedBelief, TrajectoryPoint
from companion.controllers.laws import (
    collective_thrust,
    desired_acceleration,
    desired_euler_acceleration,
    desired_tilt_jets,
    rotation_torque,
    rotor_force,
)
from companion.frames import unit_quat_from_euler
from companion.model import (
    Allocation,
    body_rates,
    euler_rates,
    state_kinematics,
)
from companion.state import VehicleState
from companion.vehicle import Vehicle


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


class InverseDynamicsController(FixedBelief):
    """Eq (9)-(13) on a nominal vehicle; implements :class:`companion.control.ControlLaw`.

    Args:
        nominal: the belief: mass, inertia, geometry, k1, k2, motor inertia and limits, drag.
        gains: C1..C4.
        use_drag: include the nominal F_res (eq 8, evaluated on the ground velocity; the
            wind is unknown) in the force A.
    """

    costly_redesign = False
    """:meth:`set_parameters` only stores the new belief."""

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

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Fly on another mass and inertia tensor from now on (the adaptive variant's hook)."""
        self._mass = float(mass_kg)
        self._inertia = np.array(inertia_kg_m2, dtype=float)
        self._I_flat = tuple(self._inertia.ravel().tolist())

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
        # unpacked once; tuples are built from the locals (cheaper than slicing)
        M = self._mass
        (px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r,
         cf, sf, ct, st, _, _, _, fx, fy, fz) = kin  # fmt: skip
        rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, jx, jy, jz, sx, sy, sz = ref.flat_nwu.tolist()
        yaw_ref = (ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2)
        trig = (cf, sf, ct, st)
        rate = (p, q, r)

        acc = desired_acceleration(
            (px, py, pz),
            (vx, vy, vz),
            (rx, ry, rz),
            (rvx, rvy, rvz),
            (rax, ray, raz),
            self._c1,
            self._c2,
        )  # eq (9), fmt: skip
        force = rotor_force(M, acc, (fx, fy, fz), self._g)
        # eq (10) with derivatives from the reference's jerk and snap (A's jets)
        phi_d, theta_d = desired_tilt_jets(
            force, (M * jx, M * jy, M * jz), (M * sx, M * sy, M * sz), yaw_ref
        )
        u0 = collective_thrust(force[2], cf, ct)  # eq (12)
        deta = euler_rates(trig, rate)
        ddeta = desired_euler_acceleration(
            (phi, theta, psi), deta, phi_d, theta_d, yaw_ref, self._c3, self._c4
        )  # eq (11)
        o0, o1, o2, o3 = self.omega_rad_s
        s0, s1, s2, s3 = self._spin
        hz = self._im * (s0 * o0 + s1 * o1 + s2 * o2 + s3 * o3)
        u1, u2, u3 = rotation_torque(self._I_flat, trig, deta, ddeta, rate, hz)  # eq (13)

        # the attitude path's targets: the attitude (phi~, theta~, psi_tr) and the body
        # rates Lambda(eta~) d(eta~)
        ph0, th0 = phi_d[0], theta_d[0]
        cos, sin = math.cos, math.sin
        target_trig = (cos(ph0), sin(ph0), cos(th0), sin(th0))
        return self.allocated_output(
            state.t_s,
            (u1, u2, u3, u0),
            unit_quat_from_euler(ph0, th0, yaw_ref[0]),
            body_rates(target_trig, (phi_d[1], theta_d[1], yaw_ref[1])),
        )

"""Full state feedback, eq (14), with gains designed from the model linearised about hover.

Linear model (about hover at heading psi, position errors expressed in the heading frame so
that x' goes with theta and y' with phi as eq (14) pairs them), state
s = (x', y', z, dx', dy', dz, phi, theta, psi, dphi, dtheta, dpsi), input
u = (U1, U2, U3, U0 - M g):

    dd x' = g theta,  dd y' = -g phi,  dd z = (U0 - M g) / M,  dd eta = I^-1 (U1, U2, U3)

The full inertia tensor enters through I^-1, so the asymmetric vehicle's coupling between
axes is designed for, not ignored. Gains: **LQR** (``scipy.linalg.solve_continuous_are``).
Why LQR rather than pole placement: the model is multi-input (4 inputs, 12 states), where a
pole set does not determine the gain (``scipy.signal.place_poles`` picks one of many, with no
say in robustness); LQR gives a unique gain with guaranteed margins (gain margin 0.5..inf,
phase margin >= 60 deg per input) and weights with physical meaning (Bryson's rule: the
largest acceptable error of each state and input). The closed-loop poles the design gives
(eigenvalues of A - B K) are kept in :attr:`StateFeedbackController.poles`.

Control law: u = u_ff - K (s - s_tr), i.e. eq (14) with every coupling term the design gives
(eq 14 keeps only the diagonal pairs; the design's other entries are small) plus the
reference's feed-forward: the tilt (phi_tr, theta_tr) and its derivatives from the reference's
acceleration, jerk and snap (as the inverse dynamics law computes them), the torque
I (Lambda ddeta_tr + dLambda deta_tr) + Omega_tr x I Omega_tr and the thrust
(M (ddz_tr + g) + F_res,z) / (cos phi cos theta). The adaptive variant re-designs K from the
identified M and I (:meth:`StateFeedbackController.set_parameters`).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from companion.control import (
    ControlOutput,
    ParameterEstimate,
    TrajectoryPoint,
    make_control_output,
    reference_floats,
    wrap_angle_rad,
)
from companion.controllers.inverse_dynamics import InverseDynamicsGains, desired_tilt_jets
from companion.model import Allocation, AllocationResult
from companion.state import VehicleState
from companion.vehicle import Vehicle

_MAX_TILT_RAD = 1.2


@dataclass(frozen=True)
class StateFeedbackGains:
    """Bryson's-rule weights of the LQR design: the largest acceptable value of each.

    Attributes:
        position_m: (x', y', z) error.
        velocity_m_s: (dx', dy', dz) error.
        angle_rad: (phi, theta, psi) error.
        angle_rate_rad_s: their rates' error.
        torque_n_m: (U1, U2, U3) effort.
        thrust_n: U0 - M g effort.
    """

    position_m: tuple[float, float, float] = (0.03, 0.03, 0.03)
    velocity_m_s: tuple[float, float, float] = (0.15, 0.15, 0.1)
    angle_rad: tuple[float, float, float] = (0.05, 0.05, 0.02)
    angle_rate_rad_s: tuple[float, float, float] = (0.8, 0.8, 0.4)
    torque_n_m: tuple[float, float, float] = (0.02, 0.02, 0.01)
    thrust_n: float = 1.0


def linearized_hover_model(
    mass_kg: float, inertia_kg_m2: np.ndarray, gravity_m_s2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the hover linearisation in the module docstring (12 states, 4 inputs)."""
    a = np.zeros((12, 12))
    a[0:3, 3:6] = np.eye(3)
    a[3, 7] = gravity_m_s2
    a[4, 6] = -gravity_m_s2
    a[6:9, 9:12] = np.eye(3)
    b = np.zeros((12, 4))
    b[5, 3] = 1.0 / mass_kg
    b[9:12, 0:3] = np.linalg.inv(np.asarray(inertia_kg_m2, dtype=float))
    return a, b


_NEWTON_MAX_STEPS = 8
_NEWTON_REL_TOL = 1e-8
"""Newton-Kleinman refinement of a re-design from the previous Riccati solution: at most
this many steps, done when a step changes K by less than this (relative, max-norm); the
convergence is quadratic, so the gain is then exact to about the square of it."""


def _riccati(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, p_start: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the continuous LQR: P the stabilising solution of the Riccati equation.

    From a previous solution ``p_start`` (a re-design after a small parameter move) by
    Newton-Kleinman steps, each one Lyapunov solve, converging quadratically to the same
    stabilising solution for a fraction of a full Riccati solve; from scratch (or when the
    start does not stabilise the new model, or the steps do not converge) by
    ``scipy.linalg.solve_continuous_are``.
    """
    r_inv = np.diag(1.0 / np.diag(r))
    if p_start is not None:
        k = r_inv @ b.T @ p_start
        # Newton-Kleinman: if the start stabilises (A, B), every iterate does
        if np.max(np.linalg.eigvals(a - b @ k).real) < 0.0:
            for _ in range(_NEWTON_MAX_STEPS):
                p = scipy.linalg.solve_continuous_lyapunov((a - b @ k).T, -(q + k.T @ r @ k))
                k_next = r_inv @ b.T @ p
                change = np.max(np.abs(k_next - k)) / max(np.max(np.abs(k_next)), 1e-300)
                k = k_next
                if change < _NEWTON_REL_TOL:
                    return k, 0.5 * (p + p.T)
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p), p


def _weights(gains: StateFeedbackGains) -> tuple[np.ndarray, np.ndarray]:
    state_max = np.array(
        [*gains.position_m, *gains.velocity_m_s, *gains.angle_rad, *gains.angle_rate_rad_s]
    )
    input_max = np.array([*gains.torque_n_m, gains.thrust_n])
    return np.diag(1.0 / state_max**2), np.diag(1.0 / input_max**2)


def lqr_gain(
    mass_kg: float, inertia_kg_m2: np.ndarray, gravity_m_s2: float, gains: StateFeedbackGains
) -> tuple[np.ndarray, np.ndarray]:
    """The LQR gain K (4x12) and the closed-loop poles eig(A - B K)."""
    a, b = linearized_hover_model(mass_kg, inertia_kg_m2, gravity_m_s2)
    q, r = _weights(gains)
    k, _ = _riccati(a, b, q, r, None)
    return k, np.linalg.eigvals(a - b @ k)


class StateFeedbackController:
    """Eq (14) with LQR gains; implements :class:`companion.control.Controller`."""

    costly_redesign = False
    """:meth:`set_parameters` is cheap for small moves (the feed-forward takes the new belief
    at once; the Riccati solve waits for a move beyond ``gain_tolerance``), so the adaptive
    wrapper need not pace it."""

    def __init__(
        self,
        nominal: Vehicle,
        gains: StateFeedbackGains | None = None,
        *,
        gain_tolerance: float = 0.01,
    ) -> None:
        if not (math.isfinite(gain_tolerance) and gain_tolerance >= 0.0):
            raise ValueError(f"gain_tolerance must be finite and >= 0, got {gain_tolerance}")
        self.gain_tolerance = float(gain_tolerance)
        self._design: tuple[float, np.ndarray] | None = None
        self.nominal = nominal
        self.gains = gains or StateFeedbackGains()
        self.allocation = Allocation(nominal)
        self._g = float(nominal.gravity_m_s2)
        self._drag = tuple(float(v) for v in nominal.drag_coefficient_n_s2_m2)
        self._k2 = float(nominal.k2_n_s2)
        self.omega_rad_s = [math.sqrt(nominal.mass_kg * self._g / (4.0 * self._k2))] * 4
        self.last_allocation: AllocationResult | None = None
        self.redesigns = 0
        outer = InverseDynamicsGains()
        self._outer = (outer.c1, outer.c2)
        self._q, self._r = _weights(self.gains)
        # the last design's Riccati solution: a re-design starts from it
        self._riccati_p: np.ndarray | None = None
        self.set_parameters(nominal.mass_kg, nominal.inertia_kg_m2)

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Fly on another mass and inertia.

        The feed-forward (thrust and torque of the reference) takes them at once; K is
        re-designed (a Riccati solve, refined from the last design's solution) when mass or
        inertia (Frobenius norm) moved by more than ``gain_tolerance`` (relative) from the
        values of the last design: the LQR gain, with its margins, hardly changes below that.
        """
        self._mass = float(mass_kg)
        self._inertia = np.array(inertia_kg_m2, dtype=float)
        self._I = tuple(map(tuple, self._inertia.tolist()))
        if self._design is not None:
            m0, i0 = self._design
            dm = abs(self._mass - m0) / m0
            di = float(np.linalg.norm(self._inertia - i0) / np.linalg.norm(i0))
            if dm <= self.gain_tolerance and di <= self.gain_tolerance:
                return
        self._design = (self._mass, self._inertia.copy())
        a, b = linearized_hover_model(self._mass, self._inertia, self._g)
        k, self._riccati_p = _riccati(a, b, self._q, self._r, self._riccati_p)
        self.K = k
        self.poles = np.linalg.eigvals(a - b @ k)
        self._K = tuple(map(tuple, k.tolist()))
        self.redesigns += 1

    def estimate(self) -> ParameterEstimate:
        """The mass and inertia the gains are designed for."""
        return ParameterEstimate(mass_kg=self._mass, inertia_kg_m2=self._inertia.copy())

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Eq (14) plus feed-forward, then the saturating inverse of eq (2)."""
        M, g = self._mass, self._g
        px, py, pz = state.pos_nwu_m.tolist()
        vx, vy, vz = state.vel_nwu_m_s.tolist()
        phi, theta, psi = state.euler_rad.tolist()
        p, q, r = state.rate_flu_rad_s.tolist()
        rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, jx, jy, jz, sx, sy, sz = reference_floats(ref)
        psi_r, dpsi_r, ddpsi_r = ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2

        # reference tilt from the reference's acceleration (flat outputs)
        phi_j, theta_j = desired_tilt_jets(
            (M * rax, M * ray, M * (raz + g)),
            (M * jx, M * jy, M * jz),
            (M * sx, M * sy, M * sz),
            (psi_r, dpsi_r, ddpsi_r),
        )
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(theta), math.sin(theta)
        tt = st / ct
        dphi = p + (sf * q + cf * r) * tt
        dtheta = cf * q - sf * r
        dpsi = (sf * q + cf * r) / ct

        # errors, horizontal ones in the heading frame of the measured yaw
        cp, sp = math.cos(psi), math.sin(psi)
        ex, ey = px - rx, py - ry
        evx, evy = vx - rvx, vy - rvy
        err = (
            cp * ex + sp * ey,
            -sp * ex + cp * ey,
            pz - rz,
            cp * evx + sp * evy,
            -sp * evx + cp * evy,
            vz - rvz,
            phi - phi_j[0],
            theta - theta_j[0],
            wrap_angle_rad(psi - psi_r),
            dphi - phi_j[1],
            dtheta - theta_j[1],
            dpsi - dpsi_r,
        )
        fb = [-sum(map(operator.mul, row, err)) for row in self._K]

        # feed-forward torque on the reference attitude: I dOmega_tr + Omega_tr x I Omega_tr
        f0, t0 = phi_j[0], theta_j[0]
        cf0, sf0, ct0, st0 = math.cos(f0), math.sin(f0), math.cos(t0), math.sin(t0)
        df0, dt0 = phi_j[1], theta_j[1]
        w0 = df0 - st0 * dpsi_r
        w1 = cf0 * dt0 + sf0 * ct0 * dpsi_r
        w2 = -sf0 * dt0 + cf0 * ct0 * dpsi_r
        aw0 = phi_j[2] - st0 * ddpsi_r - ct0 * dt0 * dpsi_r
        aw1 = (
            cf0 * theta_j[2]
            + sf0 * ct0 * ddpsi_r
            - sf0 * df0 * dt0
            + (cf0 * ct0 * df0 - sf0 * st0 * dt0) * dpsi_r
        )
        aw2 = (
            -sf0 * theta_j[2]
            + cf0 * ct0 * ddpsi_r
            - cf0 * df0 * dt0
            + (-sf0 * ct0 * df0 - cf0 * st0 * dt0) * dpsi_r
        )
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._I
        lx = i00 * w0 + i01 * w1 + i02 * w2
        ly = i10 * w0 + i11 * w1 + i12 * w2
        lz = i20 * w0 + i21 * w1 + i22 * w2
        u1 = i00 * aw0 + i01 * aw1 + i02 * aw2 + (w1 * lz - w2 * ly) + fb[0]
        u2 = i10 * aw0 + i11 * aw1 + i12 * aw2 + (w2 * lx - w0 * lz) + fb[1]
        u3 = i20 * aw0 + i21 * aw1 + i22 * aw2 + (w0 * ly - w1 * lx) + fb[2]

        # thrust: eq (14)'s M g - p (z - z_tr) - ..., plus the reference's vertical need and drag
        kz = self._drag[2]
        fz = kz * vz * abs(vz)
        tilt_cos = max(cf * ct, math.cos(_MAX_TILT_RAD))
        u0 = (M * (raz + g) + fz + fb[3]) / tilt_cos

        alloc = self.allocation.solve(u1, u2, u3, u0)
        self.last_allocation = alloc
        w2s = alloc.omega_sq_rad2_s2
        self.omega_rad_s = [math.sqrt(x) for x in w2s]
        kk = self._k2
        wr = alloc.wrench
        # the attitude target for the attitude path (where the SITL's own loop makes the
        # torques): the tilt of the reference's acceleration with a PD on the position error
        c1, c2 = self._outer
        ax = M * (rax - c1[0] * ex - c2[0] * evx)
        ay = M * (ray - c1[1] * ey - c2[1] * evy)
        az = max(M * (raz - c1[2] * (pz - rz) - c2[2] * (vz - rvz) + g), 1e-3)
        cpr, spr = math.cos(psi_r), math.sin(psi_r)
        th_t = math.atan((ax * cpr + ay * spr) / az)
        ph_t = math.atan((ax * spr - ay * cpr) * math.cos(th_t) / az)
        hf, ht, hp = 0.5 * ph_t, 0.5 * th_t, 0.5 * psi_r
        chf, shf, cht, sht = math.cos(hf), math.sin(hf), math.cos(ht), math.sin(ht)
        chp, shp = math.cos(hp), math.sin(hp)
        quat = (
            chf * cht * chp + shf * sht * shp,
            shf * cht * chp - chf * sht * shp,
            chf * sht * chp + shf * cht * shp,
            chf * cht * shp - shf * sht * chp,
        )
        return make_control_output(
            state.t_s,
            wr[:3],
            wr[3],
            (kk * w2s[0], kk * w2s[1], kk * w2s[2], kk * w2s[3]),
            alloc.saturated,
            quat,
            (w0, w1, w2),
            alloc.saturated_axes,
        )

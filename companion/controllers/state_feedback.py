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
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from companion.control import ControlOutput, FixedBelief, TrajectoryPoint, wrap_angle_rad
from companion.controllers.inverse_dynamics import InverseDynamicsGains
from companion.controllers.laws import (
    collective_thrust,
    desired_acceleration,
    desired_tilt,
    desired_tilt_jets,
    rotation_torque,
    rotor_force,
    state_feedback,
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

_NO_FORCE = (0.0, 0.0, 0.0)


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


class StateFeedbackController(FixedBelief):
    """Eq (14) with LQR gains; implements :class:`companion.control.ControlLaw`."""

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
        self._I_flat = tuple(self._inertia.ravel().tolist())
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

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Eq (14) plus feed-forward, then the saturating inverse of eq (2)."""
        return self.update_kinematics(state, ref, state_kinematics(state, self._drag))

    @property
    def drag_coefficients(self) -> tuple[float, float, float]:
        """The nominal F_res coefficients (N s^2/m^2, body FLU); the thrust's feed-forward
        uses the vertical one on the vertical velocity."""
        return self._drag

    def update_kinematics(
        self, state: VehicleState, ref: TrajectoryPoint, kin: tuple[float, ...]
    ) -> ControlOutput:
        """:meth:`update` with ``kin`` = :func:`companion.model.state_kinematics` of
        ``state`` on :attr:`drag_coefficients`, computed once by the caller (the adaptive
        wrapper shares it with the identifier)."""
        # unpacked once; tuples are built from the locals (cheaper than slicing)
        M, g = self._mass, self._g
        (px, py, pz, vx, vy, vz, phi, theta, psi, p, q, r,
         cf, sf, ct, st, _, _, _, _, _, _) = kin  # fmt: skip
        rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, jx, jy, jz, sx, sy, sz = ref.flat_nwu.tolist()
        yaw_ref = psi_r, dpsi_r, ddpsi_r = ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2
        ref_acc = (rax, ray, raz)
        cos, sin = math.cos, math.sin

        # the reference tilt (eq 10) from the reference's acceleration (flat outputs)
        phi_j, theta_j = desired_tilt_jets(
            rotor_force(M, ref_acc, _NO_FORCE, g),
            (M * jx, M * jy, M * jz),
            (M * sx, M * sy, M * sz),
            yaw_ref,
        )
        dphi, dtheta, dpsi = euler_rates((cf, sf, ct, st), (p, q, r))

        # eq (14): errors, horizontal ones in the heading frame of the measured yaw
        cp, sp = cos(psi), sin(psi)
        ex, ey = px - rx, py - ry
        evx, evy = vx - rvx, vy - rvy
        fb = state_feedback(
            self._K,
            (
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
            ),
        )

        # feed-forward torque on the reference attitude: eq (13) without feedback or rotor
        # momentum, I dOmega_tr + Omega_tr x I Omega_tr
        f0, t0 = phi_j[0], theta_j[0]
        ref_trig = (cos(f0), sin(f0), cos(t0), sin(t0))
        ref_deta = (phi_j[1], theta_j[1], dpsi_r)
        ref_rate = body_rates(ref_trig, ref_deta)
        ff = rotation_torque(
            self._I_flat, ref_trig, ref_deta, (phi_j[2], theta_j[2], ddpsi_r), ref_rate, 0.0
        )
        u1, u2, u3 = ff[0] + fb[0], ff[1] + fb[1], ff[2] + fb[2]

        # thrust: eq (14)'s M g - p (z - z_tr) - ..., plus the reference's vertical need and
        # drag, over the tilt as in eq (12)
        kz = self._drag[2]
        u0 = collective_thrust(M * (raz + g) + kz * vz * abs(vz) + fb[3], cf, ct)

        # the attitude target for the attitude path (where the SITL's own loop makes the
        # torques): eq (10) on the force of eq (9)'s acceleration (a PD on the position error)
        c1, c2 = self._outer
        acc = desired_acceleration(
            (px, py, pz), (vx, vy, vz), (rx, ry, rz), (rvx, rvy, rvz), ref_acc, c1, c2
        )
        ph_t, th_t = desired_tilt(rotor_force(M, acc, _NO_FORCE, g), psi_r)
        return self.allocated_output(
            state.t_s, (u1, u2, u3, u0), unit_quat_from_euler(ph_t, th_t, psi_r), ref_rate
        )

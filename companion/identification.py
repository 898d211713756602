"""On-line identification of mass and inertia tensor: recursive least squares, eq (15)-(19),
with the actuation errors a bench leaves in the vehicle file identified beside them.

Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M), the inertia entries as printed in the matrix (body FLU,
about the CoM; the off-diagonals of the paper's vehicle are negative).

Regression (eq 15, U = Gamma Phi, DESIGN section 3), from the applied (saturated) command and
the measured state, body FLU / inertial NWU:

- rotation, three rows linear in the six inertia entries and the actuation parameters below:
  U_rot - Omega x h - dh/dt = I dOmega + Omega x (I Omega) + (actuation terms), h the rotors'
  momentum from the modelled rotor speeds (the reaction dh/dt to the rotors' acceleration is
  on by default; eq (1) leaves it out, a real airframe feels it);
- translation, three rows in M: G(eta) U0 - F_res = M (dv + g e_z), F_res of eq (8) on the
  nominal drag coefficients and the ground velocity (the wind is unknown).

The applied wrench is the nominal allocation (eq 2) of the rotor speeds along the modelled
motor lag, each speed first limited to what its motor can reach: the allocation's limits and
the ends of the motor's nominal thrust curve (a weaker motor tops out below omega_max, and a
command beyond the curve's end gives no more thrust).

Actuation parameters (``ACTUATION_NAMES``). The paper's seven parameters cannot absorb what
a bench leaves wrong on a real quadcopter. A real propeller's yaw torque per newton of thrust,
k1/k2, is 0.01-0.03 m (the paper's k1, k2 give 5 m), so a yaw command is a differential
thrust about 15 times what the same roll torque needs on a 0.2 m arm. A motor whose thrust is
off by e turns that differential into a roll/pitch torque e k2 r_i x (omega_i^2 - mean),
which an Ixz, Iyz explains almost as well; a mean thrust error or a CoM offset adds a torque
proportional to the thrust, which leaks into the inertia through the columns with a non-zero
mean (p^2, q^2, r^2, products); a k1 error scales the yaw torque. Fitted as inertia, on a
1.4 kg airframe (k1/k2 0.015 m, 30 s from take-off, still air): curves off by 0.4 % on one
motor biased the principal moments 4.8 % (tensor norm 5.1 %, products 370 %), k1 5 % low
4.7 %, a bench file's curves (0.7-2.5 % low) and k1 (5 % low) 6.7 % (products 670 %). So the
rotation rows also identify, with their columns filtered alike:

- the CoM's offset (x, y, body FLU, m) from the point the nominal motor positions are
  measured from: the torque -c x (0, 0, U0). Its z is not observable (the thrust has no
  moment arm along z);
- a yaw torque per newton of thrust (m), the yaw part of a thrust mismatch;
- the relative error of the nominal k1 (the yaw torque's scale);
- each motor's relative thrust error about the motors' mean (three parameters, motor 4's is
  minus their sum), acting on the motor's share of the torque commands, omega_i^2 about the
  mean. They are seen only through the products of inertia (above), so one figure-eight
  trades them against the products; a prior (``thrust_error_prior_std``, 0.5 %, the spread
  a bench fit leaves between motors) is kept through the forgetting.

With them the cases above identify to 0.06-0.12 % (principal) and the bench file's to 1.7 %,
about its mean curve error (1.6 %): a thrust error common to all motors, c T = M (a + g) and
c U_rot = Gamma I, is not separable from the mass and the inertia (only the rotors' reaction
torque, known through their inertia, would tell, and it is far too small). It scales M and I
alike, which the law does not mind (it flies on M and I against the same believed thrust),
but the identified values carry it. A CoM offset of the nominal geometry is identified to
about 1 % of itself, but the inertia identified in the same flight is biased by 0.1-0.3 %
per mm of offset on the first eight with the sensors' noise on, more on longer flights
(2.4 % after 20 s at 8 mm; 0.2 % without sensor noise), for a reason not found yet: the
nominal CoM should be within a few millimetres for the 0.5 % target.

Both sides go through the same critically damped second-order low-pass filter
H(s) = wf^2 / (s + wf)^2, so derivatives of measured rates and velocities are never taken
raw: the filtered derivative s H(s) comes out of the filter's state. The equations are linear
in Phi, so filtering both sides alike leaves Phi unchanged.

RLS, eq (16)-(18) with forgetting lambda and P0 = p0 * E (eq 19; the paper's lambda = 0.95
and P0 = 1e5 E are the defaults). Rows of the two blocks share no parameter, so P stays block
diagonal and is kept as a rotation block (the inertia and the actuation parameters) and a
scalar mass block (the 7x7 matrix of Phi is assembled on request). The RLS step runs every ``update_period_s`` on the filtered regression
(the filter is the anti-aliasing for that decimation); the forgetting factor is per RLS step.

Guards (DESIGN section 3 names the hazards):

- covariance wind-up without excitation: a block is updated, and forgets, only when its
  regressor's energy exceeds a dead-zone (``min_excitation_*``; for the rotation block the
  inertia's columns: the thrust's are excited by gravity alone); trace(P) of each block is
  bounded by its initial value;
- noisy derivatives: the filter above;
- non-physical estimates: M <= 0 or outside a plausible band around the nominal, an inertia
  that is not positive definite or violates the triangle inequality of its principal moments,
  a CoM offset beyond a quarter of the shortest arm or a k1 outside a band are rejected:
  the identifier keeps the last good estimate and drops the rejected
  iteration's data with it (its information too: keeping that, as if the data had said the
  last good estimate, pinned the estimate there; the early, poorly excited windows of some
  seeds were rejected and left a bias of +1.5 % on every principal moment a figure-eight
  later);
- divergence: NaN/inf in Phi or P, or a run of rejected estimates, sets ``healthy = False``
  and freezes the identifier; the controller flies on its last good belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from companion.control import ParameterEstimate
from companion.errors import CompanionError
from companion.model import state_kinematics
from companion.state import VehicleState
from companion.vehicle import Vehicle

PARAMETER_NAMES = ("Ix", "Ixy", "Ixz", "Iy", "Iyz", "Iz", "M")
PAPER_FORGETTING = 0.95
PAPER_P0 = 1e5

# Filter channel layout: rates, rate products, torque side, rotor momentum, velocity,
# force side, the constant 1 (for g e_z filtered alike).
_CH_RATE = slice(0, 3)
_CH_PROD = slice(3, 9)  # pq, pr, qr, p^2, q^2, r^2
_CH_TORQUE = slice(9, 12)
_CH_H = 12
_CH_VEL = slice(13, 16)
_CH_FORCE = slice(16, 19)
_CH_ONE = 19
_CH_THRUST = 20
_CH_OMEGA_SQ = slice(21, 25)  # the period's mean omega_i^2 per motor
_N_CH = 25
ACTUATION_NAMES = (
    "com_x_m", "com_y_m", "yaw_per_thrust_m", "k1_error",
    "thrust_error_1", "thrust_error_2", "thrust_error_3",
)  # fmt: skip
"""The rotation block's parameters beyond the inertia (see the module docstring): the CoM's
offset from the nominal one (x, y body FLU, m), a yaw torque proportional to the thrust
(N m per N), the relative error of the nominal yaw coefficient k1, and the relative thrust
errors of motors 1-3 about the motors' mean (motor 4's is minus their sum)."""
_COLS_COM = (6, 7, 8)
_COLS_K1 = (9,)
_COLS_THRUST = (10, 11, 12)
_N_ROT_COLS = 6 + len(ACTUATION_NAMES)
_N_Z = 18
"""Filtered quantities per control period the rotation rows are linear in (see
:func:`rotation_rows`)."""
ROTATION_SETTLE_FILTER_TAUS = 6.0
"""After a period whose torques are not known the rotation rows wait this many time
constants 1/wf of the regression filter (its impulse response t wf^2 exp(-wf t) is then
down to 1.5 % of its peak), so that what the filter kept of that period has died out."""
_Z_CHUNK_FLOATS = _N_Z * 25
"""Pending per-period quantities folded into the window's second moments at once: 25
periods, 0.1 s at 250 Hz."""


class IdentificationError(CompanionError, ValueError):
    """Bad identifier settings or regression data of the wrong shape."""


def inertia_from_phi(phi: np.ndarray) -> np.ndarray:
    """The 3x3 symmetric inertia tensor of Phi's first six entries."""
    ix, ixy, ixz, iy, iyz, iz = (float(v) for v in phi[:6])
    return np.array([[ix, ixy, ixz], [ixy, iy, iyz], [ixz, iyz, iz]])


def phi_from_parameters(mass_kg: float, inertia_kg_m2: np.ndarray) -> np.ndarray:
    """Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M)."""
    i = np.asarray(inertia_kg_m2, dtype=float)
    return np.array([i[0, 0], i[0, 1], i[0, 2], i[1, 1], i[1, 2], i[2, 2], float(mass_kg)])


def is_physical_inertia(inertia_kg_m2: np.ndarray) -> bool:
    """Positive definite and the principal moments obey the triangle inequality.

    The second moment of the mass distribution, S = tr(I)/2 E - I, must be positive
    semi-definite for a real body; that is the triangle inequality. Both checks use
    principal minors in plain floats (cheaper than an eigen-decomposition).
    """
    (a, b, c), (_, d, e), (_, _, f) = np.asarray(inertia_kg_m2, dtype=float).tolist()
    return _is_physical_entries(a, b, c, d, e, f)


def _is_physical_entries(a: float, b: float, c: float, d: float, e: float, f: float) -> bool:
    """:func:`is_physical_inertia` on (Ix, Ixy, Ixz, Iy, Iyz, Iz) as plain floats."""
    if not (a > 0.0 and a * d - b * b > 0.0):
        return False
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    if det <= 0.0:
        return False
    h = 0.5 * (a + d + f)
    sa, sd, sf = h - a, h - d, h - f
    tol = -1e-12 * h * h
    if min(sa, sd, sf) < -1e-12 * h:
        return False
    if sa * sd - b * b < tol or sa * sf - c * c < tol or sd * sf - e * e < tol:
        return False
    det_s = sa * (sd * sf - e * e) - b * (b * sf - e * c) + c * (b * e - sd * c)
    return det_s >= tol * h


def rotation_regressor(rate_dot_flu: np.ndarray, products: np.ndarray) -> np.ndarray:
    """Gamma_rot (3x6) of eq (15) with I dOmega + Omega x I Omega = Gamma_rot @ (Ix, Ixy,
    Ixz, Iy, Iyz, Iz).

    ``products`` is (pq, pr, qr, p^2, q^2, r^2) (filtered alike, in the identifier).
    """
    a1, a2, a3 = (float(v) for v in rate_dot_flu)
    pq, pr, qr, pp, qq, rr = (float(v) for v in products)
    return np.array(
        [
            [a1, a2 - pr, a3 + pq, -qr, qq - rr, qr],
            [pr, a1 + qr, rr - pp, a2, a3 - pq, -pr],
            [-pq, pp - qq, a1 - qr, pq, a2 + pr, a3],
        ]
    )


def rotation_rows(z: tuple[float, ...], alloc_flat: tuple[float, ...]) -> tuple[float, ...]:
    """The three rotation rows [Gamma_rot | U] (14 floats each: the six inertia columns of
    :func:`rotation_regressor`, the actuation columns of ``ACTUATION_NAMES``, U) of one
    control period, from its filtered quantities ``z`` = (dp, dq, dr, pq, pr, qr, p^2, q^2,
    r^2, U1, U2, U3 of the rotors' drag, U3 net of the reaction torque, U0, omega_1^2 ..
    omega_4^2) and the nominal allocation ``alloc_flat`` (k2 y_i, -k2 x_i, -k1 s_i, k2).

    Linear in ``z``: the identifier keeps only sum(z z^T) per window and gets the rows'
    normal equations from it (:attr:`Identifier` ``_row_map``, built from this function).
    """
    t1, t2, yaw, t3, thrust, w0, w1, w2, w3 = z[9:]
    inertia_rows = rotation_regressor(z[0:3], z[3:9]).tolist()
    bx0, bx1, bx2, bx3, by0, by1, by2, by3, bz0, bz1, bz2, bz3, _ = alloc_flat
    # each motor's share of the torque commands: omega_i^2 about the motors' mean; a motor's
    # thrust error e_i adds e_i A_i d_i to the torque (A_i its column of eq 2), taken
    # relative to motor 4's (the errors sum to 0)
    mean = 0.25 * (w0 + w1 + w2 + w3)
    d0, d1, d2, d3 = w0 - mean, w1 - mean, w2 - mean, w3 - mean
    x3, y3, z3 = bx3 * d3, by3 * d3, bz3 * d3
    # the CoM offset x, y, the yaw per thrust, the k1 error, the thrust errors 1-3
    actuation = (
        (0.0, thrust, 0.0, 0.0, x3 - bx0 * d0, x3 - bx1 * d1, x3 - bx2 * d2),
        (-thrust, 0.0, 0.0, 0.0, y3 - by0 * d0, y3 - by1 * d1, y3 - by2 * d2),
        (0.0, 0.0, -thrust, -yaw, z3 - bz0 * d0, z3 - bz1 * d1, z3 - bz2 * d2),
    )
    return tuple(
        v
        for row, act, u in zip(inertia_rows, actuation, (t1, t2, t3), strict=True)
        for v in (*row, *act, u)
    )


class RecursiveLeastSquares:
    """Eq (16)-(18) for ``n`` parameters, any number of rows per step, with guards.

    L = P G^T (lambda E + G P G^T)^-1,  P <- (P - L G P) / lambda,  Phi <- Phi + L (U - G Phi).

    Args:
        phi0: initial estimate (eq 19: zero off-line, the nominal on-line).
        forgetting: lambda in (0, 1].
        p0: P0 = p0 * E.
        trace_max: bound on trace(P) (default n * p0): rescaled down when exceeded.
        min_excitation: dead-zone: a step whose regressor energy sum(G^2) is below it is
            skipped (neither update nor forgetting), so P cannot wind up without excitation.
    """

    def __init__(
        self,
        phi0: np.ndarray,
        forgetting: float = PAPER_FORGETTING,
        p0: float = PAPER_P0,
        trace_max: float | None = None,
        min_excitation: float = 0.0,
    ) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise IdentificationError(f"forgetting must be in (0, 1], got {forgetting}")
        if not (p0 > 0.0 and math.isfinite(p0)):
            raise IdentificationError(f"p0 must be > 0, got {p0}")
        self.phi = np.array(phi0, dtype=float)
        n = self.phi.size
        self.P = p0 * np.eye(n)
        self.forgetting = float(forgetting)
        self.trace_max = float(n * p0 if trace_max is None else trace_max)
        self.min_excitation = float(min_excitation)
        self.updates = 0
        self.skipped = 0
        self.residual_var = 0.0
        # P^-1, kept by update_normal for the P object it belongs to
        self._info = np.eye(n) / p0
        self._info_of: np.ndarray | None = None
        # the state before the last update_normal (references: every step makes new arrays)
        self._before: tuple[object, ...] | None = None

    def update(self, gamma: np.ndarray, u: np.ndarray) -> bool:
        """One step of eq (16)-(18) with rows ``gamma`` (m x n) and ``u`` (m,): the step of
        :meth:`update_normal` on their normal equations (the same step, by the matrix
        inversion lemma); also keeps the rows' residual variance (forgotten alike). False
        if dead-zoned or if the data are not finite."""
        gamma = np.atleast_2d(np.asarray(gamma, dtype=float))
        u = np.asarray(u, dtype=float)
        err = u - gamma @ self.phi
        if not self.update_normal(gamma.T @ gamma, gamma.T @ u):
            return False
        lam = self.forgetting
        self.residual_var = lam * self.residual_var + (1.0 - lam) * float(err @ err) / err.size
        return True

    def update_normal(
        self, gram: np.ndarray, rhs: np.ndarray, excitation: float | None = None
    ) -> bool:
        """One step of eq (16)-(18) from normal equations (G^T G, G^T U) instead of the rows
        G, U: the one implementation of the step (the identifier's, and :meth:`update`'s).

        Written in information form (matrix inversion lemma): P <- (lambda P^-1 + G^T G)^-1,
        Phi <- Phi + P (G^T U - G^T G Phi). One Cholesky factorisation, which is also the
        positive-definiteness test, instead of a gain solve and an eigen-decomposition.
        False if dead-zoned (``excitation``, by default trace(G^T G) = sum(G^2), below
        ``min_excitation``) or if the information matrix is not positive definite
        (non-finite data); the state is then left as it was.
        """
        gram = np.asarray(gram, dtype=float)
        self._before = None
        if excitation is None:
            excitation = float(gram.trace())
        if excitation < self.min_excitation:
            self.skipped += 1
            return False
        step = self.peek_normal(gram, rhs)
        if step is None:
            return False
        phi, P, info = step
        self._before = (
            self.phi,
            self.P,
            self._info,
            self._info_of,
            self.updates,
            self.residual_var,
        )
        self.phi = phi
        self.P = P
        self._info = info
        self._info_of = P
        self.updates += 1
        return True

    def peek_normal(
        self, gram: np.ndarray, rhs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(Phi, P, P^-1) that :meth:`update_normal` would make of these normal equations,
        without the dead-zone and without changing the state; None if the information
        matrix is not positive definite."""
        P = self.P
        if self._info_of is not P:
            # P was set from outside (or this is the first step): its inverse afresh
            inv_p = _spd_inverse(P)
            if inv_p is None:
                return None
            self._info = inv_p
            self._info_of = P
        info = self._info * self.forgetting
        info += gram
        P = _spd_inverse(info)
        if P is None:
            return None
        tr = float(P.trace())
        if tr > self.trace_max:
            k = self.trace_max / tr
            P *= k
            info = info / k
        phi = self.phi + P @ (np.asarray(rhs, dtype=float) - gram @ self.phi)
        return phi, P, info

    def revert(self) -> bool:
        """Undo the last :meth:`update_normal`: estimate, P, its information and the residual
        as they were before it (False if there is nothing to undo).

        For an iteration whose estimate a guard rejects: its data are dropped together with
        its estimate. Restoring only the estimate would keep the information the rejected
        data carried and pin the estimate there, with the confidence of data that said
        something else.
        """
        before = self._before
        if before is None:
            return False
        phi, P, info, info_of, updates, residual_var = before
        self.phi, self.P, self._info, self._info_of = phi, P, info, info_of  # type: ignore[assignment]
        self.updates, self.residual_var = updates, residual_var  # type: ignore[assignment]
        self._before = None
        return True


_dot = np.dot


def _frozen_eye(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


_EYES = {n: _frozen_eye(n) for n in range(1, _N_ROT_COLS + 1)}


def _spd_inverse(a: np.ndarray) -> np.ndarray | None:
    """The inverse of a symmetric positive definite matrix (symmetrised), or None if ``a``
    is not positive definite. LAPACK's Cholesky routines directly: numpy's and scipy's
    wrappers cost ten times the factorisation of a 6x6 matrix."""
    c, bad = lapack.dpotrf(a)
    if bad:
        return None
    # the solve for E gives the full inverse, symmetric to rounding (no symmetrisation is
    # needed: the information form recomputes P from P^-1 afresh, nothing accumulates)
    n = a.shape[0]
    eye = _EYES.get(n)
    x, bad = lapack.dpotrs(c, np.eye(n) if eye is None else eye)
    if bad:
        return None
    return x


class _ScalarRLS:
    """The mass block: :meth:`RecursiveLeastSquares.update_normal` for one parameter in
    plain floats (its state is read every control period by the running mass estimate);
    a test pins the two equal. The trace bound of one parameter is a floor on P^-1."""

    def __init__(self, phi0: float, forgetting: float, p0: float, min_excitation: float) -> None:
        self.phi = float(phi0)
        self.info = 1.0 / p0  # P^-1
        self.info_min = 1.0 / p0
        self.forgetting = forgetting
        self.min_excitation = min_excitation
        self.updates = 0
        self.residual_var = 0.0

    def update_normal(self, gg: float, gu: float, uu: float) -> bool:
        """One iteration (eq 16-18) from averaged normal equations sum(g^2), sum(g u),
        sum(u^2); also sets the residual variance of the averaged rows."""
        if gg < self.min_excitation:
            return False
        lam = self.forgetting
        phi = self.phi
        self.info = max(lam * self.info + gg, self.info_min)
        self.phi = phi + (gu - gg * phi) / self.info
        self.updates += 1
        e2 = uu - 2.0 * self.phi * gu + self.phi * self.phi * gg
        self.residual_var = max(e2, 0.0) / 3.0
        return True

    @property
    def P(self) -> float:
        return 1.0 / self.info


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of :class:`Identifier` (defaults: the paper's lambda and P0).

    Attributes:
        forgetting: lambda of eq (16)-(17), per RLS iteration.
        p0: P0 = p0 * E (eq 19).
        update_period_s: one RLS iteration: the filtered regression of every control period
            in a window of this length, averaged into one block of normal equations
            (compressed to a square regressor, so eq (16)-(18) apply unchanged). With the
            paper's lambda = 0.95 the memory is about 20 iterations, i.e. 10 s at 0.5 s.
        filter_hz: corner of the regression filter H(s) = wf^2/(s + wf)^2, wf = 2 pi f.
        min_excitation_rotation: dead-zone on the trace of an iteration's averaged
            Gamma_rot^T Gamma_rot over the inertia's columns, (rad/s^2)^2.
        min_excitation_mass: dead-zone on an iteration's averaged sum(Gamma_M^2), (m/s^2)^2.
        running_mass_min_excitation: the same dead-zone for the running mass estimate
            between iterations. Lower: gravity excites the vertical equation from the first
            sample, only the regression filter's rise from rest delays the information, and
            adopting the estimate is guarded by its standard deviation
            (:attr:`Identifier.mass_std_now`); a wrong mass at take-off costs height every
            period it is flown.
        mass_only: identify M only (the attitude path, where torques are not known).
        motor_reaction_torque: include -dh/dt in the torque side.
        mass_band: estimates outside [M_nom / band, M_nom * band] are rejected as non-physical.
        inertia_band: likewise for trace(I).
        max_rejections: this many non-physical estimates in a row mark the identifier unhealthy.
        command_lag_s: time constant of the first-order lag between the commanded and the
            actual rotor speeds, modelled in the regression (the applied wrench is the period's
            mean of A omega^2 along the lag). None: the nominal vehicle file's
            ``time_constant_s`` (the companion's bench-measured belief); 0: no lag model (the
            commanded wrench is taken as applied).
        warmup_s: the regression starts this long after the first sample, once the lag
            model (which starts at the first command, as if the rotors were already there)
            has converged to the real rotors; about three motor time constants.
        horizontal_mass_rows: use the horizontal translational rows for M as well as the
            vertical one.
        identify_com_offset: identify the torques proportional to the thrust that the
            nominal geometry and curves leave out: the CoM's offset (x, y) from the nominal
            one and a yaw torque per newton of thrust (a thrust mismatch between the motors
            shows up as both).
        identify_yaw_coefficient: identify the relative error of the nominal k1.
        identify_thrust_mismatch: identify each motor's thrust error relative to the
            motors' mean (the mean itself is not separable from M and I).
        thrust_error_prior_std: the prior belief in those errors: 0 with this relative
            standard deviation, kept through the forgetting (None: no prior). The errors are
            seen through the products of inertia only (see the module docstring), so a
            short flight without it trades them against the products.
        k1_error_prior_std: the same for the relative k1 error (the scale a bench leaves:
            5 %). Where k1/k2 is large (the paper's 5 m) yaw torque and Iz are told apart
            only by the gyroscopic and reaction terms, and one eight without it traded them
            (Iz 1.4 % low on a seed); on a real propeller's ratio the data decide.
        com_offset_max_m: an identified CoM offset beyond this is rejected as non-physical
            (None: a quarter of the shortest motor arm of the nominal geometry).
        yaw_coefficient_band: an identified k1 outside [k1 / band, k1 * band] is rejected.
    """

    forgetting: float = PAPER_FORGETTING
    p0: float = PAPER_P0
    update_period_s: float = 0.5
    filter_hz: float = 2.0
    min_excitation_rotation: float = 1e-3
    min_excitation_mass: float = 1.0
    running_mass_min_excitation: float = 0.1
    mass_only: bool = False
    motor_reaction_torque: bool = True
    mass_band: float = 4.0
    inertia_band: float = 4.0
    max_rejections: int = 50
    command_lag_s: float | None = None
    warmup_s: float = 0.02
    horizontal_mass_rows: bool = True
    identify_com_offset: bool = True
    identify_yaw_coefficient: bool = True
    identify_thrust_mismatch: bool = True
    thrust_error_prior_std: float | None = 0.005
    k1_error_prior_std: float | None = 0.05
    com_offset_max_m: float | None = None
    yaw_coefficient_band: float = 2.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise IdentificationError(f"forgetting must be in (0, 1], got {self.forgetting}")
        for name in (
            "p0", "update_period_s", "filter_hz", "mass_band", "inertia_band",
            "yaw_coefficient_band",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise IdentificationError(f"{name} must be finite and > 0, got {value}")
        if self.mass_band <= 1.0 or self.inertia_band <= 1.0 or self.yaw_coefficient_band <= 1.0:
            raise IdentificationError(
                "mass_band, inertia_band and yaw_coefficient_band must be > 1"
            )
        com_max = self.com_offset_max_m
        if com_max is not None and not (math.isfinite(com_max) and com_max > 0.0):
            raise IdentificationError(f"com_offset_max_m must be finite and > 0, got {com_max}")
        lag = self.command_lag_s
        if lag is not None and not (math.isfinite(lag) and lag >= 0.0):
            raise IdentificationError(f"command_lag_s must be finite and >= 0, got {lag}")
        gate = self.running_mass_min_excitation
        if not (math.isfinite(gate) and gate >= 0.0):
            raise IdentificationError(f"running_mass_min_excitation must be >= 0, got {gate}")
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 0.0):
            raise IdentificationError(f"warmup_s must be finite and >= 0, got {self.warmup_s}")


class RegressionFilter:
    """H(s) = wf^2/(s+wf)^2 on many channels at once, exact ZOH discretisation per dt.

    After :meth:`step`, ``y`` is H[u] and ``dy`` is s H[u] (the filtered derivative).
    The state is kept as plain-float lists (:meth:`advance_floats` is the identifier's hot
    path: numpy costs about a microsecond per call on arrays this small).
    """

    def __init__(self, n_channels: int, corner_hz: float) -> None:
        self.wf = 2.0 * math.pi * corner_hz
        self._n = int(n_channels)
        # two (3, n) buffers used alternately: rows y, dy and the sample; one step is one
        # (2, 3) @ (3, n) product into the other buffer's first two rows
        self._bufs = (np.zeros((3, self._n)), np.zeros((3, self._n)))
        # views of each buffer's state rows (y, dy) and sample row, made once
        self._states = (self._bufs[0][:2], self._bufs[1][:2])
        self._inputs = (self._bufs[0][2], self._bufs[1][2])
        self._cur = 0
        self._initialised = False
        self._dt = -1.0
        self._coef = np.zeros((2, 3))

    @property
    def y(self) -> np.ndarray:
        """H[u] after the last step, one entry per channel."""
        return self._bufs[self._cur][0].copy()

    @property
    def dy(self) -> np.ndarray:
        """s H[u] (the filtered derivative) after the last step."""
        return self._bufs[self._cur][1].copy()

    def _discretise(self, dt_s: float) -> None:
        wf = self.wf
        a = np.array([[0.0, 1.0, 0.0], [-wf * wf, -2.0 * wf, wf * wf], [0.0, 0.0, 0.0]])
        ed = scipy.linalg.expm(a * dt_s)
        self._coef = np.ascontiguousarray(ed[:2, :3])
        self._dt = dt_s

    def step(self, dt_s: float, u: np.ndarray) -> None:
        """Feed sample ``u`` held for ``dt_s`` seconds."""
        values = np.asarray(u, dtype=float).ravel()
        if values.size != self._n:
            raise IdentificationError(f"the filter has {self._n} channels, got {values.size}")
        if not self._initialised:
            buf = self._bufs[self._cur]
            buf[0] = values
            buf[1] = 0.0
            self._initialised = True
            return
        self.advance_floats(dt_s, values.tolist())

    def start_at_rest(self) -> None:
        """Zero state: every channel is taken as 0 before the next sample (a switched-on
        signal), instead of the default constant-history start."""
        self._bufs[self._cur][:2] = 0.0
        self._initialised = True

    def advance_floats(self, dt_s: float, u: list[float]) -> list[list[float]]:
        """One step from the current state with sample ``u`` (plain floats, one per
        channel); returns the new [y, dy] as plain-float lists."""
        if abs(dt_s - self._dt) > 1e-9:
            self._discretise(dt_s)
        cur = self._cur
        self._cur = nxt = cur ^ 1
        self._inputs[cur][:] = u
        out = self._states[nxt]
        _dot(self._coef, self._bufs[cur], out=out)
        return out.tolist()


class Identifier:
    """Identification of Phi from the applied command and the measured state.

    Call :meth:`update` once per control period with the state measured now and the command
    applied since the previous call. :meth:`estimate` is the last good estimate.

    Per control period the regression sample is built (the applied wrench is the period's
    mean along the modelled motor lag; the state side is the mean of the period's two ends,
    so both sides describe the same interval), filtered, and its normal equations are
    accumulated. Every ``update_period_s`` the window's averaged normal equations make one
    RLS iteration (eq 16-18). The mass, a single parameter, also has a running estimate
    between iterations (the iteration the window would give if it ended now), so that it is
    usable a few control periods after the start.
    """

    def __init__(self, nominal: Vehicle, config: IdentifierConfig | None = None) -> None:
        self.config = config or IdentifierConfig()
        cfg = self.config
        self.nominal = nominal
        self._g = float(nominal.gravity_m_s2)
        self._drag = tuple(float(v) for v in nominal.drag_coefficient_n_s2_m2)
        self._im = float(nominal.motor_inertia_kg_m2)
        self._spin = tuple(float(s) for s in nominal.spin_signs)
        self._lag = float(
            nominal.time_constant_s if cfg.command_lag_s is None else cfg.command_lag_s
        )
        pos = nominal.motor_positions_flu_m
        k1, k2 = float(nominal.k1_n_m_s2), float(nominal.k2_n_s2)
        self._alloc = (
            tuple(k2 * float(y) for y in pos[:, 1]),
            tuple(-k2 * float(x) for x in pos[:, 0]),
            tuple(-k1 * s for s in self._spin),
            k2,
        )
        self._alloc_flat = (*self._alloc[0], *self._alloc[1], *self._alloc[2], k2)
        self._k1 = k1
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
        phi0 = phi_from_parameters(nominal.mass_kg, nominal.inertia_kg_m2)
        # rows r of [Gamma_rot | U] = _row_map[r] @ z (rotation_rows is linear in z)
        basis = [rotation_rows(tuple(e), self._alloc_flat) for e in np.eye(_N_Z).tolist()]
        self._row_map = np.array(basis).T.reshape(3, _N_ROT_COLS + 1, _N_Z)
        # the rotation block's columns of the full regression (inertia, then the actuation
        # parameters asked for) and the column of U after them
        extra = [
            *(_COLS_COM if cfg.identify_com_offset else ()),
            *(_COLS_K1 if cfg.identify_yaw_coefficient else ()),
            *(_COLS_THRUST if cfg.identify_thrust_mismatch else ()),
        ]
        self._rot_cols = np.array([0, 1, 2, 3, 4, 5, *extra, _N_ROT_COLS])
        self._extra_cols = tuple(extra)
        # the rotation block's slots of the thrust errors, for their prior
        # the rotation block's slots with a prior (thrust errors, k1 error) and its std
        priors = []
        if cfg.identify_thrust_mismatch and cfg.thrust_error_prior_std is not None:
            priors += [(c, cfg.thrust_error_prior_std) for c in _COLS_THRUST]
        if cfg.identify_yaw_coefficient and cfg.k1_error_prior_std is not None:
            priors += [(c, cfg.k1_error_prior_std) for c in _COLS_K1]
        self._prior_slots = [6 + extra.index(c) for c, _ in priors]
        self._prior_inv_var = np.array([1.0 / (std * std) for _, std in priors])
        n_rot = 6 + len(extra)
        arms = np.hypot(*nominal.motor_positions_flu_m[:, :2].T)
        self._com_max = (
            0.25 * float(arms.min()) if cfg.com_offset_max_m is None else cfg.com_offset_max_m
        )
        self.rotation = RecursiveLeastSquares(
            np.concatenate([phi0[:6], np.zeros(len(extra))]),
            cfg.forgetting,
            cfg.p0,
            trace_max=n_rot * cfg.p0,
            min_excitation=cfg.min_excitation_rotation,
        )
        self._good_actuation = [0.0] * len(ACTUATION_NAMES)
        self.mass = _ScalarRLS(float(phi0[6]), cfg.forgetting, cfg.p0, cfg.min_excitation_mass)
        self.filter = RegressionFilter(_N_CH, cfg.filter_hz)
        self._good = phi0.copy()
        self._nominal_mass = float(nominal.mass_kg)
        self._nominal_trace = float(np.trace(nominal.inertia_kg_m2))
        self._t0: float | None = None
        self._last_t: float | None = None
        self._next_rls_t: float | None = None
        self._rejections = 0
        self._omega_lag: tuple[float, ...] | None = None
        self._prev_state: list[float] | None = None
        self._offsets: tuple[float, ...] | None = None
        self._rotation_from = -math.inf
        self._window_start: float | None = None
        self._reset_window()
        self._mass_samples = 0
        self._mean_dt = 0.0
        self._mass_info_before = self.mass.info
        self.iterations = 0
        self.rejected = 0
        self.healthy = True
        self.reason = ""
        self.mass_std_now = math.inf
        """:meth:`mass_relative_std` as of the last :meth:`update` (kept by it, so that the
        adaptive wrapper reads it every period for free)."""

    def _reset_window(self) -> None:
        self._n = 0
        self._m_gg = 0.0
        self._m_gu = 0.0
        self._m_uu = 0.0
        # the window's per-period quantities z of rotation_rows, 18 floats per control
        # period, folded into the window's sum(z z^T) (one product) every 25 periods
        # (_Z_CHUNK_FLOATS), so that no single period carries the whole window's
        # conversion to an array
        self._zs: list[float] = []
        self._zz = np.zeros((_N_Z, _N_Z))

    # ------------------------------------------------------------------ queries

    @property
    def phi(self) -> np.ndarray:
        """The last good Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M)."""
        return self._good.copy()

    @property
    def mass_kg(self) -> float:
        """The last good mass (the running estimate between RLS iterations)."""
        return float(self._good[6])

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """The last good inertia tensor (3x3, FLU, about the CoM)."""
        return inertia_from_phi(self._good)

    @property
    def window_periods(self) -> int:
        """Control periods in the RLS window open now."""
        return self._n

    def covariance(self) -> np.ndarray:
        """The 7x7 P (block diagonal: inertia block and mass)."""
        p = np.zeros((7, 7))
        p[:6, :6] = self.rotation.P[:6, :6]
        p[6, 6] = self.mass.P
        return p

    def estimate(self) -> ParameterEstimate:
        """The last good mass and inertia with P, the health flag and the identified
        actuation (:attr:`actuation`)."""
        com_x, com_y, yaw_per_thrust, k1_error = self._good_actuation[:4]
        cfg = self.config
        return ParameterEstimate(
            mass_kg=float(self._good[6]),
            inertia_kg_m2=inertia_from_phi(self._good),
            covariance=self.covariance(),
            healthy=self.healthy,
            com_offset_xy_flu_m=(com_x, com_y) if cfg.identify_com_offset else None,
            yaw_torque_per_thrust_m=yaw_per_thrust if cfg.identify_com_offset else None,
            k1_n_m_s2=self._k1 * (1.0 + k1_error) if cfg.identify_yaw_coefficient else None,
        )

    def motor_thrust_errors(self) -> tuple[float, float, float, float]:
        """Each motor's identified relative thrust error about the motors' mean (sum 0)."""
        e1, e2, e3 = self._good_actuation[4:]
        return (e1, e2, e3, -(e1 + e2 + e3))

    @property
    def actuation(self) -> dict[str, float]:
        """The last good actuation parameters by :data:`ACTUATION_NAMES` (zero when not
        identified): the CoM's offset from the nominal one (x, y body FLU, m), the yaw
        torque per newton of thrust (m) and the relative error of the nominal k1."""
        return dict(zip(ACTUATION_NAMES, self._good_actuation, strict=True))

    def relative_std(self) -> np.ndarray:
        """Estimated standard deviation of each Phi entry relative to its scale (7,).

        From the residual variance of the regression and the information gathered, treating
        the control periods' samples as independent (so an optimistic figure when the
        disturbance is correlated, e.g. gusts); inertia entries are scaled by a third of the
        inertia's trace, mass by the mass. Infinite before any data.
        """
        out = [math.inf] * 7
        n_win = self._samples_per_window()
        if self.rotation.updates:
            good = self._good
            scale = max(float(good[0] + good[3] + good[5]), 1e-12) / 3.0
            k = self.rotation.residual_var / n_win
            sqrt = math.sqrt
            diag = self.rotation.P.diagonal()[:6].tolist()
            out[:6] = [sqrt(max(k * v, 0.0)) / scale for v in diag]
        info = self._mass_info_now()
        if self._mass_samples >= 2 and info > 0.0:
            out[6] = math.sqrt(self._mass_residual_var() / (info * n_win)) / max(
                float(self._good[6]), 1e-12
            )
        return np.array(out)

    def mass_relative_std(self) -> float:
        """The mass entry of :meth:`relative_std` alone (plain floats, every period)."""
        if self._mass_samples < 2:
            return math.inf
        # _mass_info_now and _mass_residual_var written out (called every control period)
        n_win = self._samples_per_window()
        mass = self.mass
        m_gg = self._m_gg
        info = self.config.forgetting * mass.info + m_gg / n_win
        if info <= 0.0:
            return math.inf
        phi = float(self._good[6])
        var_win = 0.0
        n = self._n
        if n:
            e2 = self._m_uu - 2.0 * phi * self._m_gu + phi * phi * m_gg
            var_win = max(e2, 0.0) / (3.0 * n)
        res = var_win if mass.updates == 0 else max(mass.residual_var, var_win)
        return math.sqrt(res / (info * n_win)) / max(phi, 1e-12)

    @property
    def mass_samples(self) -> int:
        """Control periods that have entered the mass regression so far."""
        return self._mass_samples

    def _samples_per_window(self) -> float:
        dt = self._mean_dt if self._mean_dt > 0.0 else 0.004
        return max(self.config.update_period_s / dt, 1.0)

    def _mass_info_now(self) -> float:
        """The mass block's information with the open window counted pro rata."""
        n_win = self._samples_per_window()
        return self.config.forgetting * self.mass.info + self._m_gg / n_win

    def _mass_residual_var(self) -> float:
        phi = float(self._good[6])
        var_win = 0.0
        if self._n:
            e2 = self._m_uu - 2.0 * phi * self._m_gu + phi * phi * self._m_gg
            var_win = max(e2, 0.0) / (3.0 * self._n)
        if self.mass.updates == 0:
            return var_win
        return max(self.mass.residual_var, var_win)

    # ------------------------------------------------------------------ update

    def update(
        self,
        state: VehicleState,
        torque_flu_n_m: np.ndarray,
        thrust_n: float,
        omega_rad_s: np.ndarray,
        rotation_known: bool = True,
    ) -> bool:
        """Feed one period: ``state`` measured now, the wrench and rotor speeds commanded
        for the period that ends now. Returns True when an RLS iteration ran.

        With a lag model (``command_lag_s`` > 0, the default) the applied wrench is computed
        from ``omega_rad_s`` through the lag and the nominal geometry (eq 2), and the
        ``torque_flu_n_m``/``thrust_n`` arguments are not used.

        ``rotation_known`` False: the period's thrust is good but its torques are not (motor
        outputs too sparse to tell, :mod:`companion.motor_outputs`): the mass rows take it,
        the rotation rows skip it and the regression filter's settling after it
        (:data:`ROTATION_SETTLE_FILTER_TAUS`).
        """
        if not self.healthy:
            return False
        try:
            kin: tuple[float, ...] | None = state_kinematics(state, self._drag)
        except ValueError:  # an infinite angle: reported as a non-finite state below
            kin = None
        return self.update_kinematics(
            state.t_s, kin, torque_flu_n_m, thrust_n, omega_rad_s, rotation_known
        )

    @property
    def drag_coefficients(self) -> tuple[float, float, float]:
        """The nominal F_res coefficients (N s^2/m^2, body FLU) of the translational rows."""
        return self._drag

    def update_kinematics(
        self,
        t_s: float,
        kin: tuple[float, ...] | None,
        torque_flu_n_m: np.ndarray,
        thrust_n: float,
        omega_rad_s: np.ndarray | list[float],
        rotation_known: bool = True,
    ) -> bool:
        """:meth:`update` with the state at ``t_s`` given as ``kin`` =
        :func:`companion.model.state_kinematics` on :attr:`drag_coefficients` (computed
        once by the caller and shared with the law), or None for a state it could not be
        computed from (an infinite angle)."""
        if not self.healthy:
            return False
        cfg = self.config
        t = float(t_s)
        if not rotation_known:
            self._rotation_from = t + ROTATION_SETTLE_FILTER_TAUS / self.filter.wf
        last_t = self._last_t
        if last_t is None:
            dt = 0.0
            self._t0 = t
            self._mean_dt = 0.0
            self._next_rls_t = t + cfg.warmup_s + cfg.update_period_s
        else:
            dt = t - last_t
            if not dt > 0.0:
                return False
            mean_dt = self._mean_dt
            self._mean_dt = dt if mean_dt == 0.0 else 0.9 * mean_dt + 0.1 * dt
        self._last_t = t
        if kin is None:
            self._fail("non-finite state")
            return False
        (_, _, _, vx, vy, vz, phi_e, theta_e, psi_e, p, q, r,
         _, _, _, _, r02, r12, r22, fx, fy, fz) = kin  # fmt: skip
        isfinite = math.isfinite
        if not (isfinite(p + q + r + vx + vy + vz + phi_e + theta_e + psi_e) and isfinite(t)):
            self._fail("non-finite state")
            return False
        if type(omega_rad_s) is not list:
            omega_rad_s = [float(w) for w in omega_rad_s]
        o0, o1, o2, o3 = omega_rad_s
        # the speeds the motors can reach (a saturated command gives no more)
        lo0, hi0, lo1, hi1, lo2, hi2, lo3, hi3 = self._omega_limits
        o0 = lo0 if o0 < lo0 else (hi0 if o0 > hi0 else o0)
        o1 = lo1 if o1 < lo1 else (hi1 if o1 > hi1 else o1)
        o2 = lo2 if o2 < lo2 else (hi2 if o2 > hi2 else o2)
        o3 = lo3 if o3 < lo3 else (hi3 if o3 > hi3 else o3)
        s0, s1, s2, s3 = self._spin
        lag = self._lag
        if lag > 0.0:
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
            self._omega_lag = (o0 + d0 * a, o1 + d1 * a, o2 + d2 * a, o3 + d3 * a)
            m0 = o0 * o0 + 2.0 * o0 * d0 * c1 + d0 * d0 * c2
            m1 = o1 * o1 + 2.0 * o1 * d1 * c1 + d1 * d1 * c2
            m2 = o2 * o2 + 2.0 * o2 * d2 * c1 + d2 * d2 * c2
            m3 = o3 * o3 + 2.0 * o3 * d3 * c1 + d3 * d3 * c2
            (bx0, bx1, bx2, bx3, by0, by1, by2, by3,
             bz0, bz1, bz2, bz3, k2) = self._alloc_flat  # fmt: skip
            u1 = bx0 * m0 + bx1 * m1 + bx2 * m2 + bx3 * m3
            u2 = by0 * m0 + by1 * m1 + by2 * m2 + by3 * m3
            u3 = bz0 * m0 + bz1 * m1 + bz2 * m2 + bz3 * m3
            u0 = k2 * (m0 + m1 + m2 + m3)
            hz = self._im * (
                s0 * (o0 + d0 * c1)
                + s1 * (o1 + d1 * c1)
                + s2 * (o2 + d2 * c1)
                + s3 * (o3 + d3 * c1)
            )
        else:
            u1, u2, u3 = (float(v) for v in torque_flu_n_m)
            u0 = float(thrust_n)
            hz = self._im * (s0 * o0 + s1 * o1 + s2 * o2 + s3 * o3)
            m0, m1, m2, m3 = o0 * o0, o1 * o1, o2 * o2, o3 * o3
        # state-only quantities at this instant: rates, products, velocity, thrust axis, drag
        pq, pr, qr, pp, qq, rr = p * q, p * r, q * r, p * p, q * q, r * r
        prev = self._prev_state
        self._prev_state = (p, q, r, pq, pr, qr, pp, qq, rr, vx, vy, vz, r02, r12, r22, fx, fy, fz)
        if prev is None or t - self._t0 < cfg.warmup_s - 1e-9:
            return False
        (p_, q_, r_, pq_, pr_, qr_, pp_, qq_, rr_,
         vx_, vy_, vz_, r02_, r12_, r22_, fx_, fy_, fz_) = prev  # fmt: skip
        o = self._offsets
        if o is None:
            # The filter starts from rest here with the rates and velocity taken relative to
            # their values at the start of this period: then the filtered equations hold
            # exactly from the first sample on (no guessed history), whatever the vehicle
            # was doing. Only the derivatives of those channels are used, so the offsets
            # change nothing else.
            self._offsets = o = (p_, q_, r_, vx_, vy_, vz_)
            self.filter.start_at_rest()
        # the command describes the period that ends now: take the state at its middle
        mp, mq = 0.5 * (p + p_), 0.5 * (q + q_)
        sample = [
            mp - o[0], mq - o[1], 0.5 * (r + r_) - o[2],
            0.5 * (pq + pq_), 0.5 * (pr + pr_), 0.5 * (qr + qr_),
            0.5 * (pp + pp_), 0.5 * (qq + qq_), 0.5 * (rr + rr_),
            u1 - mq * hz, u2 + mp * hz, u3,
            hz,
            0.5 * (vx + vx_) - o[3], 0.5 * (vy + vy_) - o[4], 0.5 * (vz + vz_) - o[5],
            0.5 * (r02 + r02_) * u0 - 0.5 * (fx + fx_),
            0.5 * (r12 + r12_) * u0 - 0.5 * (fy + fy_),
            0.5 * (r22 + r22_) * u0 - 0.5 * (fz + fz_),
            1.0,
            u0,
            m0, m1, m2, m3,
        ]  # fmt: skip
        y, dy = self.filter.advance_floats(dt, sample)

        # the window's normal equations (plain floats, written out: a hot path)
        gz = dy[15] + self._g * y[19]
        if cfg.horizontal_mass_rows:
            gx, gy = dy[13], dy[14]
            fx, fy, fz = y[16], y[17], y[18]
            m_gg = self._m_gg + (gx * gx + gy * gy + gz * gz)
            self._m_gu += gx * fx + gy * fy + gz * fz
            self._m_uu += fx * fx + fy * fy + fz * fz
        else:
            fz = y[18]
            m_gg = self._m_gg + gz * gz
            self._m_gu += gz * fz
            self._m_uu += fz * fz
        self._m_gg = m_gg
        self._mass_samples += 1
        self._n = n = self._n + 1
        if not cfg.mass_only and t >= self._rotation_from:
            # z of rotation_rows (its rows are built per window from sum(z z^T))
            zs = self._zs
            zs += dy[:3]
            zs += y[3:12]
            zs.append(y[11] - dy[12] if cfg.motor_reaction_torque else y[11])
            zs += y[20:25]
            if len(zs) >= _Z_CHUNK_FLOATS:
                self._fold_rows()

        if t + 1e-9 < self._next_rls_t:
            # the running mass: the mass the open window would give if it ended now
            # (guarded like an iteration), and mass_std_now in the same pass
            mean_dt = self._mean_dt
            n_win = cfg.update_period_s / (mean_dt if mean_dt > 0.0 else 0.004)
            if n_win < 1.0:
                n_win = 1.0
            mass = self.mass
            info = cfg.forgetting * mass.info + m_gg / n_win
            if info <= 0.0:
                self.mass_std_now = math.inf
                return False
            good_phi = self._good
            good = float(good_phi[6])
            if m_gg / n >= cfg.running_mass_min_excitation:
                phi = mass.phi
                candidate = phi + (self._m_gu / n_win - (m_gg / n_win) * phi) / info
                band = cfg.mass_band
                nominal = self._nominal_mass
                if isfinite(candidate) and (nominal / band < candidate < nominal * band):
                    good_phi[6] = good = candidate
            if self._mass_samples < 2:
                self.mass_std_now = math.inf
                return False
            e2 = self._m_uu - 2.0 * good * self._m_gu + good * good * m_gg
            var_win = max(e2, 0.0) / (3.0 * n)
            res = max(mass.residual_var, var_win) if mass.updates else var_win
            self.mass_std_now = math.sqrt(res / (info * n_win)) / max(good, 1e-12)
            return False
        self._next_rls_t += cfg.update_period_s
        if self._next_rls_t <= t:
            self._next_rls_t = t + cfg.update_period_s
        self._rls_step()
        self.mass_std_now = self.mass_relative_std()
        return True

    def _fold_rows(self) -> None:
        """Add the pending periods' z z^T to the window's sum."""
        if self._zs:
            z = np.array(self._zs).reshape(-1, _N_Z)
            self._zz += z.T @ z
            self._zs = []

    def _window_normal_equations(self) -> np.ndarray:
        """[Gamma_rot | U]^T [Gamma_rot | U] summed over the open window (14x14: the
        inertia's six columns, the seven actuation columns, U): sum over the three rows r of
        L_r (sum z z^T) L_r^T."""
        self._fold_rows()
        m = self._row_map
        return np.einsum("rij,jk,rlk->il", m, self._zz, m)

    def _rls_step(self) -> None:
        n = self._n
        self._mass_info_before = self.mass.info
        if n:
            inv = 1.0 / n
            self.mass.update_normal(self._m_gg * inv, self._m_gu * inv, self._m_uu * inv)
            if not self.config.mass_only:
                aug, gram, rhs = self._rotation_normal_equations()
                rot = self.rotation
                # the dead-zone on the inertia's columns: the thrust's columns are excited by
                # gravity alone, and would let P forget without the rotation excited
                if rot.update_normal(gram, rhs, float(gram[:6, :6].trace())):
                    # the residual of the averaged rows: w^T aug w with w = (-Phi, 1)
                    w = np.append(-rot.phi, 1.0)
                    e2 = float(w @ aug @ w)
                    rot.residual_var = max(e2, 0.0) / 3.0
        self._reset_window()
        self.iterations += 1
        self._accept_or_reject()

    def _rotation_normal_equations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The open window's averaged [Gamma | U]^T [Gamma | U] over the rotation block's
        columns, and from it the normal equations (gram, rhs) with the priors added."""
        n = self._n
        cols = self._rot_cols
        aug = self._window_normal_equations()[np.ix_(cols, cols)] * (1.0 / n)
        gram, rhs = aug[:-1, :-1], aug[:-1, -1]
        prior = self._prior_slots
        if prior:
            gram = gram.copy()
            gram[prior, prior] += self._prior_weight(aug, n) * self._prior_inv_var
        return aug, gram, rhs

    def provisional_inertia(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The inertia the open window would give if it ended now, and the relative standard
        deviations of its six entries (as :meth:`relative_std`); None when
        the window has no data, is below the dead-zone, or the estimate is not physical.

        The window's data count pro rata (its share of a full window), as in the running
        mass. For a belief that has not adopted an identified inertia yet: the excitation
        that identifies it (the first yaw of a flight, after a climb that excites nothing)
        can arrive just after an iteration, and every period flown on the wrong inertia
        then costs tracking until the next one.
        """
        n = self._n
        if self.config.mass_only or not self.healthy or n == 0:
            return None
        aug, gram, rhs = self._rotation_normal_equations()
        if float(gram[:6, :6].trace()) < self.config.min_excitation_rotation:
            return None
        n_win = self._samples_per_window()
        share = min(n / n_win, 1.0)
        rot = self.rotation
        step = rot.peek_normal(gram * share, rhs * share)
        if step is None:
            return None
        phi, p, _ = step
        ix, ixy, ixz, iy, iyz, iz = phi[:6].tolist()
        trace = ix + iy + iz
        band = self.config.inertia_band
        if not (
            self._nominal_trace / band < trace < self._nominal_trace * band
            and _is_physical_entries(ix, ixy, ixz, iy, iyz, iz)
        ):
            return None
        w = np.append(-phi, 1.0)
        res = max(float(w @ aug @ w), 0.0) / 3.0
        if rot.updates:
            res = max(res, rot.residual_var)
        k = res / n_win
        rel = np.sqrt(np.maximum(k * p.diagonal()[:6], 0.0)) / (trace / 3.0)
        return inertia_from_phi(phi), rel

    def _prior_weight(self, aug: np.ndarray, n: int) -> float:
        """sigma_e^2 (1 - lambda) / n: times 1 / std^2, the information per iteration (in the
        averaged rows' units) of a prior that a parameter is 0 with that deviation, so that
        with forgetting the prior keeps the weight of one observation of it (sigma_e^2 the
        rows' residual variance)."""
        rot = self.rotation
        res = rot.residual_var
        if not rot.updates:
            w = np.append(-rot.phi, 1.0)
            res = max(float(w @ aug @ w), 0.0) / 3.0
        return (1.0 - self.config.forgetting) * res / n

    def _accept_or_reject(self) -> None:
        # plain floats: this runs in the control period of every RLS iteration
        mass_c = self.mass.phi
        mass_only = self.config.mass_only
        block = self._good[:6].tolist() if mass_only else self.rotation.phi.tolist()
        ix, ixy, ixz, iy, iyz, iz = block[:6]
        actuation = list(self._good_actuation)
        if not mass_only:
            for col, value in zip(self._extra_cols, block[6:], strict=True):
                actuation[col - 6] = value
        total = ix + ixy + ixz + iy + iyz + iz + mass_c + sum(actuation)
        if not (math.isfinite(total) and math.isfinite(float(self.rotation.P.sum()))):
            self._fail("non-finite estimate or covariance")
            return
        cfg = self.config
        band_m, band_i, band_k = cfg.mass_band, cfg.inertia_band, cfg.yaw_coefficient_band
        mass_ok = self._nominal_mass / band_m < mass_c < self._nominal_mass * band_m
        trace = ix + iy + iz
        com_x, com_y, _, k1_error = actuation[:4]
        inertia_ok = (
            self._nominal_trace / band_i < trace < self._nominal_trace * band_i
            and _is_physical_entries(ix, ixy, ixz, iy, iyz, iz)
            and math.hypot(com_x, com_y) <= self._com_max
            and 1.0 / band_k < 1.0 + k1_error < band_k
        )
        candidate = np.array((ix, ixy, ixz, iy, iyz, iz, mass_c))
        if mass_ok and inertia_ok:
            self._good = candidate
            self._good_actuation = actuation
            self._rejections = 0
            return
        self.rejected += 1
        self._rejections += 1
        # keep the last good estimate: restart the rejected block from it
        if not mass_ok:
            # undo the iteration: neither its estimate nor its information is kept
            self.mass.phi = float(self._good[6])
            self.mass.info = getattr(self, "_mass_info_before", self.mass.info)
        # undo the iteration, its information with its estimate (see revert)
        if not (inertia_ok or mass_only or self.rotation.revert()):
            self.rotation.phi = np.array(
                [*self._good[:6], *(self._good_actuation[c - 6] for c in self._extra_cols)]
            )
        if mass_ok:
            self._good[6] = candidate[6]
        if inertia_ok:
            self._good[:6] = candidate[:6]
            self._good_actuation = actuation
        if self._rejections >= self.config.max_rejections:
            self._fail(f"{self._rejections} non-physical estimates in a row")

    def _fail(self, reason: str) -> None:
        self.healthy = False
        self.reason = reason

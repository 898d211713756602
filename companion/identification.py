"""On-line identification of mass and inertia tensor: recursive least squares, eq (15)-(19).

Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M), the inertia entries as printed in the matrix (body FLU,
about the CoM; the off-diagonals of the paper's vehicle are negative).

Regression (eq 15, U = Gamma Phi, DESIGN section 3), from the applied (saturated) command and
the measured state, body FLU / inertial NWU:

- rotation, three rows linear in the six inertia entries:
  U_rot - Omega x h - dh/dt = I dOmega + Omega x (I Omega), h the rotors' momentum from the
  commanded speeds (the reaction dh/dt to the rotors' acceleration is on by default; eq (1)
  leaves it out, a real airframe feels it);
- translation, three rows in M: G(eta) U0 - F_res = M (dv + g e_z), F_res of eq (8) on the
  nominal drag coefficients and the ground velocity (the wind is unknown).

Both sides go through the same critically damped second-order low-pass filter
H(s) = wf^2 / (s + wf)^2, so derivatives of measured rates and velocities are never taken
raw: the filtered derivative s H(s) comes out of the filter's state. The equations are linear
in Phi, so filtering both sides alike leaves Phi unchanged.

RLS, eq (16)-(18) with forgetting lambda and P0 = p0 * E (eq 19; the paper's lambda = 0.95
and P0 = 1e5 E are the defaults). Rows of the two blocks share no parameter, so P stays block
diagonal and is kept as a 6x6 inertia block and a scalar mass block (the 7x7 matrix is
assembled on request). The RLS step runs every ``update_period_s`` on the filtered regression
(the filter is the anti-aliasing for that decimation); the forgetting factor is per RLS step.

Guards (DESIGN section 3 names the hazards):

- covariance wind-up without excitation: a block is updated, and forgets, only when its
  regressor's energy exceeds a dead-zone (``min_excitation_*``); trace(P) of each block is
  bounded by its initial value;
- noisy derivatives: the filter above;
- non-physical estimates: M <= 0 or outside a plausible band around the nominal, an inertia
  that is not positive definite or violates the triangle inequality of its principal moments
  are rejected: the identifier keeps the last good estimate;
- divergence: NaN/inf in Phi or P, or a run of rejected estimates, sets ``healthy = False``
  and freezes the identifier; the controller flies on its last good belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from companion.control import ParameterEstimate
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
_N_CH = 20


class IdentificationError(ValueError):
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
    (a, b, c), (_, d, e), (_, _, f) = inertia_kg_m2.tolist()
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
    """Gamma_rot (3x6) with I dOmega + Omega x I Omega = Gamma_rot @ (Ix, Ixy, Ixz, Iy, Iyz, Iz).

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

    def update(self, gamma: np.ndarray, u: np.ndarray) -> bool:
        """One step with rows ``gamma`` (m x n) and ``u`` (m,); False if dead-zoned."""
        gamma = np.atleast_2d(gamma)
        if float(np.sum(gamma * gamma)) < self.min_excitation:
            self.skipped += 1
            return False
        lam = self.forgetting
        P = self.P
        pg = P @ gamma.T
        s = gamma @ pg
        s[np.diag_indices_from(s)] += lam
        gain = np.linalg.solve(s, pg.T).T
        err = np.asarray(u, dtype=float) - gamma @ self.phi
        self.phi = self.phi + gain @ err
        P = (P - gain @ pg.T) / lam
        P = 0.5 * (P + P.T)
        tr = float(np.trace(P))
        if tr > self.trace_max:
            P *= self.trace_max / tr
        self.P = P
        self.updates += 1
        m = err.size
        self.residual_var = lam * self.residual_var + (1.0 - lam) * float(err @ err) / m
        return True


class _ScalarRLS:
    """The mass block: one parameter, several rows, in information form (plain floats)."""

    def __init__(self, phi0: float, forgetting: float, p0: float, min_excitation: float) -> None:
        self.phi = float(phi0)
        self.info = 1.0 / p0  # P^-1
        self.info_min = 1.0 / p0
        self.forgetting = forgetting
        self.min_excitation = min_excitation
        self.updates = 0
        self.residual_var = 0.0

    def update(self, gammas: tuple[float, ...], us: tuple[float, ...]) -> bool:
        energy = sum(g * g for g in gammas)
        if energy < self.min_excitation:
            return False
        phi = self.phi
        cross = 0.0
        e2 = 0.0
        for g, u in zip(gammas, us, strict=True):
            e = u - g * phi
            cross += g * e
            e2 += e * e
        lam = self.forgetting
        # P_k^-1 = lambda P^-1 + G^T G (eq 16-17 by the matrix inversion lemma); L = P_k G^T.
        self.info = max(lam * self.info + energy, self.info_min)
        self.phi = phi + cross / self.info
        self.updates += 1
        self.residual_var = lam * self.residual_var + (1.0 - lam) * e2 / len(gammas)
        return True

    @property
    def P(self) -> float:
        return 1.0 / self.info


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of :class:`Identifier` (defaults: the paper's lambda and P0).

    Attributes:
        forgetting: lambda of eq (16)-(17), per RLS step.
        p0: P0 = p0 * E (eq 19).
        update_period_s: time between RLS steps (the regression filter runs every update).
        filter_hz: corner of the regression filter H(s) = wf^2/(s + wf)^2, wf = 2 pi f.
        min_excitation_rotation: dead-zone on sum(Gamma_rot^2), (rad/s^2)^2.
        min_excitation_mass: dead-zone on sum(Gamma_M^2), (m/s^2)^2.
        mass_only: identify M only (the attitude path, where torques are not known).
        motor_reaction_torque: include -dh/dt in the torque side.
        mass_band: estimates outside [M_nom / band, M_nom * band] are rejected as non-physical.
        inertia_band: likewise for trace(I).
        max_rejections: this many non-physical estimates in a row mark the identifier unhealthy.
        command_lag_s: time constant of a first-order lag applied to the commanded wrench
            before the regression (a model of the motors' response; 0: none, the default,
            since the controller is not told the motors' lag).
    """

    forgetting: float = PAPER_FORGETTING
    p0: float = PAPER_P0
    update_period_s: float = 0.1
    filter_hz: float = 1.5
    min_excitation_rotation: float = 0.05
    min_excitation_mass: float = 1.0
    mass_only: bool = False
    motor_reaction_torque: bool = True
    mass_band: float = 4.0
    inertia_band: float = 4.0
    max_rejections: int = 50
    command_lag_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise IdentificationError(f"forgetting must be in (0, 1], got {self.forgetting}")
        for name in ("p0", "update_period_s", "filter_hz", "mass_band", "inertia_band"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise IdentificationError(f"{name} must be finite and > 0, got {value}")
        if self.mass_band <= 1.0 or self.inertia_band <= 1.0:
            raise IdentificationError("mass_band and inertia_band must be > 1")


class RegressionFilter:
    """H(s) = wf^2/(s+wf)^2 on many channels at once, exact ZOH discretisation per dt.

    After :meth:`step`, ``y`` is H[u] and ``dy`` is s H[u] (the filtered derivative).
    """

    def __init__(self, n_channels: int, corner_hz: float) -> None:
        self.wf = 2.0 * math.pi * corner_hz
        self.y = np.zeros(n_channels)
        self.dy = np.zeros(n_channels)
        self._initialised = False
        self._dt = -1.0
        self._coef = (0.0,) * 6

    def _discretise(self, dt_s: float) -> None:
        wf = self.wf
        a = np.array([[0.0, 1.0, 0.0], [-wf * wf, -2.0 * wf, wf * wf], [0.0, 0.0, 0.0]])
        ed = scipy.linalg.expm(a * dt_s)
        self._coef = (ed[0, 0], ed[0, 1], ed[0, 2], ed[1, 0], ed[1, 1], ed[1, 2])
        self._dt = dt_s

    def step(self, dt_s: float, u: np.ndarray) -> None:
        """Feed sample ``u`` held for ``dt_s`` seconds."""
        if not self._initialised:
            self.y = np.array(u, dtype=float)
            self.dy = np.zeros_like(self.y)
            self._initialised = True
            return
        if abs(dt_s - self._dt) > 1e-9:
            self._discretise(dt_s)
        a11, a12, b1, a21, a22, b2 = self._coef
        y, dy = self.y, self.dy
        self.y = a11 * y + a12 * dy + b1 * u
        self.dy = a21 * y + a22 * dy + b2 * u


class Identifier:
    """Identification of Phi from the applied command and the measured state.

    Call :meth:`update` once per control period with the state measured now and the command
    applied since the previous call. :meth:`estimate` is the last good estimate.
    """

    def __init__(self, nominal: Vehicle, config: IdentifierConfig | None = None) -> None:
        self.config = config or IdentifierConfig()
        cfg = self.config
        self.nominal = nominal
        self._g = float(nominal.gravity_m_s2)
        self._drag = tuple(float(v) for v in nominal.drag_coefficient_n_s2_m2)
        self._im = float(nominal.motor_inertia_kg_m2)
        self._spin = tuple(float(s) for s in nominal.spin_signs)
        phi0 = phi_from_parameters(nominal.mass_kg, nominal.inertia_kg_m2)
        self.rotation = RecursiveLeastSquares(
            phi0[:6],
            cfg.forgetting,
            cfg.p0,
            trace_max=6 * cfg.p0,
            min_excitation=cfg.min_excitation_rotation,
        )
        self.mass = _ScalarRLS(float(phi0[6]), cfg.forgetting, cfg.p0, cfg.min_excitation_mass)
        self.filter = RegressionFilter(_N_CH, cfg.filter_hz)
        self._good = phi0.copy()
        self._nominal_mass = float(nominal.mass_kg)
        self._nominal_trace = float(np.trace(nominal.inertia_kg_m2))
        self._last_t: float | None = None
        self._next_rls_t: float | None = None
        self._rejections = 0
        self._lagged: list[float] | None = None
        self.rejected = 0
        self.healthy = True
        self.reason = ""

    # ------------------------------------------------------------------ queries

    @property
    def phi(self) -> np.ndarray:
        """The last good Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M)."""
        return self._good.copy()

    def covariance(self) -> np.ndarray:
        """The 7x7 P (block diagonal: inertia block and mass)."""
        p = np.zeros((7, 7))
        p[:6, :6] = self.rotation.P
        p[6, 6] = self.mass.P
        return p

    def estimate(self) -> ParameterEstimate:
        """The last good mass and inertia with P and the health flag."""
        return ParameterEstimate(
            mass_kg=float(self._good[6]),
            inertia_kg_m2=inertia_from_phi(self._good),
            covariance=self.covariance(),
            healthy=self.healthy,
        )

    def relative_std(self) -> np.ndarray:
        """Estimated standard deviation of each Phi entry relative to its scale (7,).

        sigma^2 P_ii with sigma^2 the running a-priori residual variance; inertia entries are
        scaled by the trace of the inertia, mass by the mass. Infinite before any update.
        """
        out = np.full(7, math.inf)
        if self.rotation.updates:
            scale = max(self._good[0] + self._good[3] + self._good[5], 1e-12) / 3.0
            var = self.rotation.residual_var * np.diag(self.rotation.P)
            out[:6] = np.sqrt(np.maximum(var, 0.0)) / scale
        if self.mass.updates:
            out[6] = math.sqrt(self.mass.residual_var * self.mass.P) / max(self._good[6], 1e-12)
        return out

    # ------------------------------------------------------------------ update

    def update(
        self,
        state: VehicleState,
        torque_flu_n_m: np.ndarray,
        thrust_n: float,
        omega_rad_s: np.ndarray,
    ) -> bool:
        """Feed one period: ``state`` measured now, the wrench and rotor speeds applied since
        the previous call. Returns True when an RLS step ran."""
        if not self.healthy:
            return False
        t = float(state.t_s)
        if self._last_t is None:
            dt = 0.0
            self._next_rls_t = t + self.config.update_period_s
        else:
            dt = t - self._last_t
            if dt <= 0.0:
                return False
        self._last_t = t
        if not state.is_finite():
            self._fail("non-finite state")
            return False
        p, q, r = state.rate_flu_rad_s.tolist()
        vx, vy, vz = state.vel_nwu_m_s.tolist()
        phi_e, theta_e, psi_e = state.euler_rad.tolist()
        u1, u2, u3 = (float(v) for v in torque_flu_n_m)
        om = [float(w) for w in omega_rad_s]
        sp = self._spin
        hz = self._im * (sp[0] * om[0] + sp[1] * om[1] + sp[2] * om[2] + sp[3] * om[3])
        cf, sf = math.cos(phi_e), math.sin(phi_e)
        ct, st = math.cos(theta_e), math.sin(theta_e)
        cp, spsi = math.cos(psi_e), math.sin(psi_e)
        r00, r01, r02 = ct * cp, sf * st * cp - cf * spsi, cf * st * cp + sf * spsi
        r10, r11, r12 = ct * spsi, sf * st * spsi + cf * cp, cf * st * spsi - sf * cp
        r20, r21, r22 = -st, sf * ct, cf * ct
        kx, ky, kz = self._drag
        bx = r00 * vx + r10 * vy + r20 * vz
        by = r01 * vx + r11 * vy + r21 * vz
        bz = r02 * vx + r12 * vy + r22 * vz
        fbx, fby, fbz = kx * bx * abs(bx), ky * by * abs(by), kz * bz * abs(bz)
        u0 = float(thrust_n)
        lag = self.config.command_lag_s
        if lag > 0.0:
            if self._lagged is None or dt <= 0.0:
                self._lagged = [u1, u2, u3, u0, hz]
            else:
                a = math.exp(-dt / lag)
                cur = (u1, u2, u3, u0, hz)
                self._lagged = [
                    a * o + (1.0 - a) * c for o, c in zip(self._lagged, cur, strict=True)
                ]
            u1, u2, u3, u0, hz = self._lagged
        sample = np.array(
            [
                p, q, r,
                p * q, p * r, q * r, p * p, q * q, r * r,
                u1 - q * hz, u2 + p * hz, u3,
                hz,
                vx, vy, vz,
                r02 * u0 - (r00 * fbx + r01 * fby + r02 * fbz),
                r12 * u0 - (r10 * fbx + r11 * fby + r12 * fbz),
                r22 * u0 - (r20 * fbx + r21 * fby + r22 * fbz),
                1.0,
            ]
        )  # fmt: skip
        self.filter.step(dt, sample)
        assert self._next_rls_t is not None
        if t + 1e-9 < self._next_rls_t:
            return False
        self._next_rls_t += self.config.update_period_s
        if self._next_rls_t <= t:
            self._next_rls_t = t + self.config.update_period_s
        self._rls_step()
        return True

    def _rls_step(self) -> None:
        y, dy = self.filter.y, self.filter.dy
        g = self._g
        one = float(y[_CH_ONE])
        dv = dy[_CH_VEL]
        force = y[_CH_FORCE]
        gammas = (float(dv[0]), float(dv[1]), float(dv[2]) + g * one)
        self.mass.update(gammas, (float(force[0]), float(force[1]), float(force[2])))
        if not self.config.mass_only:
            gamma_rot = rotation_regressor(dy[_CH_RATE], y[_CH_PROD])
            torque = y[_CH_TORQUE].copy()
            if self.config.motor_reaction_torque:
                torque[2] -= float(dy[_CH_H])
            self.rotation.update(gamma_rot, torque)
        self._accept_or_reject()

    def _accept_or_reject(self) -> None:
        candidate = self._good.copy()
        candidate[6] = self.mass.phi
        if not self.config.mass_only:
            candidate[:6] = self.rotation.phi
        if not (np.all(np.isfinite(candidate)) and np.all(np.isfinite(self.rotation.P))):
            self._fail("non-finite estimate or covariance")
            return
        band_m, band_i = self.config.mass_band, self.config.inertia_band
        mass_ok = self._nominal_mass / band_m < candidate[6] < self._nominal_mass * band_m
        inertia = inertia_from_phi(candidate)
        trace = float(np.trace(inertia))
        inertia_ok = (
            self._nominal_trace / band_i < trace < self._nominal_trace * band_i
            and is_physical_inertia(inertia)
        )
        if mass_ok and inertia_ok:
            self._good = candidate
            self._rejections = 0
            return
        self.rejected += 1
        self._rejections += 1
        # keep the last good estimate: restart the rejected block from it
        if not mass_ok:
            self.mass.phi = float(self._good[6])
        if not inertia_ok:
            self.rotation.phi = self._good[:6].copy()
        if mass_ok:
            self._good[6] = candidate[6]
        if inertia_ok:
            self._good[:6] = candidate[:6]
        if self._rejections >= self.config.max_rejections:
            self._fail(f"{self._rejections} non-physical estimates in a row")

    def _fail(self, reason: str) -> None:
        self.healthy = False
        self.reason = reason

"""The identifier: the RLS iterations (eq 16-18) on the window's normal equations of the
filtered regression of eq (15) (:mod:`~companion.identification.regression`), the running
mass between them, the guards, and the estimate with its confidence (described in
:mod:`companion.identification`)."""

from __future__ import annotations

import math

import numpy as np

from companion.control import ParameterEstimate
from companion.identification.config import (
    IdentifierConfig,
    k1_error_prior_std,
    mass_forgetting,
)
from companion.identification.regression import NonFiniteStateError, Regression
from companion.identification.regressors import (
    _COLS_COM,
    _COLS_K1,
    _COLS_THRUST,
    _N_ROT_COLS,
    ACTUATION_NAMES,
    _is_physical_entries,
    inertia_from_phi,
    phi_from_parameters,
)
from companion.identification.rls import (
    ROWS_PER_PERIOD,
    RecursiveLeastSquares,
    ScalarRLS,
    normal_residual,
    scalar_normal_residual,
)
from companion.model import state_kinematics
from companion.state import VehicleState
from companion.vehicle import Vehicle

_DEFAULT_DT_S = 0.004
"""The control period taken before the second sample gives one, s (250 Hz)."""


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
        self._drag = tuple(float(v) for v in nominal.drag_coefficient_n_s2_m2)
        self._k1 = float(nominal.k1_n_m_s2)
        phi0 = phi_from_parameters(nominal.mass_kg, nominal.inertia_kg_m2)
        self._regression = Regression(nominal, cfg)
        self._window = self._regression.window
        # the rotation block's columns of the full regression (inertia, then the actuation
        # parameters asked for) and the column of U after them
        extra = [
            *(_COLS_COM if cfg.identify_com_offset else ()),
            *(_COLS_K1 if cfg.identify_yaw_coefficient else ()),
            *(_COLS_THRUST if cfg.identify_thrust_mismatch else ()),
        ]
        self._rot_cols = np.array([0, 1, 2, 3, 4, 5, *extra, _N_ROT_COLS])
        self._extra_cols = tuple(extra)
        # the rotation block's slots with a prior (thrust errors, k1 error) and its std
        priors = []
        if cfg.identify_thrust_mismatch and cfg.thrust_error_prior_std is not None:
            priors += [(c, cfg.thrust_error_prior_std) for c in _COLS_THRUST]
        k1_std = k1_error_prior_std(nominal, cfg)
        if cfg.identify_yaw_coefficient and k1_std is not None:
            priors += [(c, k1_std) for c in _COLS_K1]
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
        self.mass = ScalarRLS(float(phi0[6]), mass_forgetting(cfg), cfg.p0, cfg.min_excitation_mass)
        self._good = phi0.copy()
        self._nominal_mass = float(nominal.mass_kg)
        self._nominal_trace = float(np.trace(nominal.inertia_kg_m2))
        self._next_rls_t: float | None = None
        self._rejections = 0
        self._mass_info_before = self.mass.info
        self.iterations = 0
        self.rejected = 0
        self.healthy = True
        self.reason = ""
        self.mass_std_now = math.inf
        """:meth:`mass_relative_std` as of the last :meth:`update` (kept by it, so that the
        adaptive wrapper reads it every period for free)."""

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
    def regression_start_s(self) -> float | None:
        """The time from which periods enter the regression, s on the samples' clock (the
        first sample's time plus ``warmup_s``; the RLS iterations run every
        ``update_period_s`` from it); None before the first sample."""
        t0 = self._regression.t0_s
        return None if t0 is None else t0 + self.config.warmup_s

    @property
    def mass_warmup_s(self) -> float:
        """How long after its first sample the mass rows start, s (``mass_warmup_s``, or
        :data:`~companion.identification.config.WARMUP_LAG_TAUS` time
        constants of the lag model, at least ``warmup_s``)."""
        return self._regression.mass_warmup_s

    @property
    def mass_rows_start_s(self) -> float | None:
        """The time from which periods enter the mass rows, s on the samples' clock (the
        first sample's time plus :attr:`mass_warmup_s`); None before the first sample."""
        reg = self._regression
        return None if reg.t0_s is None else reg.t0_s + reg.mass_warmup_s

    @property
    def window_periods(self) -> int:
        """Control periods in the RLS window open now."""
        return self._window.periods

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
        if info > 0.0:
            out[6] = self._mass_std(info, n_win)
        return np.array(out)

    def mass_relative_std(self) -> float:
        """The mass entry of :meth:`relative_std` alone (plain floats)."""
        return self._mass_std(self._mass_info_now(), self._samples_per_window())

    @property
    def mass_samples(self) -> int:
        """Control periods that have entered the mass regression so far."""
        return self._regression.mass_samples

    def _samples_per_window(self) -> float:
        mean_dt = self._regression.mean_dt_s
        return max(self.config.update_period_s / (mean_dt if mean_dt > 0.0 else _DEFAULT_DT_S), 1.0)

    def _mass_info_now(self) -> float:
        """The mass block's information with the open window counted pro rata."""
        return self.mass.forgetting * self.mass.info + self._window.gg / self._samples_per_window()

    def _mass_std(self, info: float, n_win: float) -> float:
        """The mass's relative standard deviation given the block's information ``info``
        with the open window counted pro rata (``n_win`` periods per window): from the
        residual variance of the rows (the last iteration's, or the open window's if
        larger), the periods taken as independent; infinite before two periods."""
        if self._regression.mass_samples < 2:
            return math.inf
        phi = float(self._good[6])
        var_win = 0.0
        window = self._window
        n = window.periods
        if n:
            residual = scalar_normal_residual(window.gg, window.gu, window.uu, phi)
            var_win = residual / (ROWS_PER_PERIOD * n)
        mass = self.mass
        res = var_win if mass.updates == 0 else max(mass.residual_var, var_win)
        return math.sqrt(res / (info * n_win)) / max(phi, 1e-12)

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
        (:data:`~companion.identification.regression.ROTATION_SETTLE_FILTER_TAUS`).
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
        if self._next_rls_t is None:  # the first sample: the iterations' clock starts
            self._next_rls_t = t + cfg.warmup_s + cfg.update_period_s
        try:
            entered = self._regression.add_period(
                t, kin, torque_flu_n_m, thrust_n, omega_rad_s, rotation_known
            )
        except NonFiniteStateError as exc:
            self._fail(str(exc))
            return False
        if not entered:
            return False
        if t + 1e-9 < self._next_rls_t:
            self._update_running_mass()
            return False
        self._next_rls_t += cfg.update_period_s
        if self._next_rls_t <= t:
            self._next_rls_t = t + cfg.update_period_s
        self._rls_step()
        self.mass_std_now = self.mass_relative_std()
        return True

    def _update_running_mass(self) -> None:
        """The running mass: the mass the open window would give if it ended now (the
        iteration's estimate, guarded like one), and :attr:`mass_std_now` in the same pass
        on the same information."""
        window = self._window
        # _samples_per_window written out (every control period)
        mean_dt = self._regression.mean_dt_s
        n_win = self.config.update_period_s / (mean_dt if mean_dt > 0.0 else _DEFAULT_DT_S)
        if n_win < 1.0:
            n_win = 1.0
        gg = window.gg
        info, candidate = self.mass.peek_normal(gg / n_win, window.gu / n_win)
        cfg = self.config
        if gg / window.periods >= cfg.running_mass_min_excitation:
            band = cfg.mass_band
            nominal = self._nominal_mass
            if math.isfinite(candidate) and (nominal / band < candidate < nominal * band):
                self._good[6] = candidate
        self.mass_std_now = self._mass_std(info, n_win)

    def _rls_step(self) -> None:
        window = self._window
        n = window.periods
        self._mass_info_before = self.mass.info
        if n:
            inv = 1.0 / n
            self.mass.update_normal(window.gg * inv, window.gu * inv, window.uu * inv)
            if not self.config.mass_only:
                aug, gram, rhs = self._rotation_normal_equations()
                rot = self.rotation
                # the dead-zone on the inertia's columns: the thrust's columns are excited by
                # gravity alone, and would let P forget without the rotation excited
                if rot.update_normal(gram, rhs, float(gram[:6, :6].trace())):
                    rot.residual_var = normal_residual(aug, rot.phi) / ROWS_PER_PERIOD
        window.reset()
        self.iterations += 1
        self._accept_or_reject()

    def _rotation_normal_equations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The open window's averaged [Gamma | U]^T [Gamma | U] over the rotation block's
        columns, and from it the normal equations (gram, rhs) with the priors added."""
        n = self._window.periods
        cols = self._rot_cols
        aug = self._window.rotation_normal_equations()[np.ix_(cols, cols)] * (1.0 / n)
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
        n = self._window.periods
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
        res = normal_residual(aug, phi) / ROWS_PER_PERIOD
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
            res = normal_residual(aug, rot.phi) / ROWS_PER_PERIOD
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
            self.mass.info = self._mass_info_before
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

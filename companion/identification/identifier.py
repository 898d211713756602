"""The identifier: the filtered regression of eq (15) from the applied command and the
measured state, the RLS iterations per window and the guards (described in
:mod:`companion.identification`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control import ParameterEstimate
from companion.identification.applied import AppliedWrench
from companion.identification.config import (
    WARMUP_LAG_TAUS,
    IdentifierConfig,
    k1_error_prior_std,
    mass_forgetting,
)
from companion.identification.filter import RegressionFilter
from companion.identification.regressors import (
    _COLS_COM,
    _COLS_K1,
    _COLS_THRUST,
    _N_ROT_COLS,
    _N_Z,
    ACTUATION_NAMES,
    RowMapGram,
    _is_physical_entries,
    inertia_from_phi,
    phi_from_parameters,
    rotation_rows,
)
from companion.identification.rls import RecursiveLeastSquares, _ScalarRLS
from companion.model import state_kinematics
from companion.state import VehicleState
from companion.vehicle import Vehicle

# Filter channel layout: rates, rate products, torque side, rotor momentum, velocity,
# force side, the constant 1 (for g e_z filtered alike).
_CH_RATE = slice(0, 3)
_CH_PROD = slice(3, 9)  # pq, pr, qr, p^2, q^2, r^2
_CH_TORQUE = slice(9, 12)
_CH_H = 12
_CH_VEL = slice(13, 16)
_CH_MASS = slice(13, 20)  # the mass rows' channels: velocity, force side, the constant 1
_CH_FORCE = slice(16, 19)
_CH_ONE = 19
_CH_THRUST = 20
_CH_OMEGA_SQ = slice(21, 25)  # the period's mean omega_i^2 per motor
_N_CH = 25
_ROTATION_CHANNELS = (
    *range(_CH_RATE.start, _CH_H + 1),
    _CH_THRUST,
    *range(_CH_OMEGA_SQ.start, _CH_OMEGA_SQ.stop),
)
"""The filter channels only the rotation rows read."""
_SLOTS_ROTATION = (0, 1, 2, 6)
"""The offsets the rotation rows' channels read: the rates and the rotor momentum (the
offsets are the rates p, q, r, the velocity x, y, z and the rotor momentum, in that order)."""
_SLOTS_VELOCITY = (3, 4, 5)
"""The offsets the mass rows' channels read: the velocity."""


@dataclass(frozen=True)
class _RowsStart:
    """A one-time start of a block's rows after the regression's (see
    :meth:`Identifier._start_rows`): once the lag model has converged for the mass rows
    (``mass_warmup_s``), and once it has reached the rotors' speeds and the law's first
    moments on the unidentified belief are over for the rotation rows
    (``rotation_lag_settle_taus``, ``rotation_start_s``). Nothing of the periods before,
    which the filter would otherwise carry on, reaches the rows: the lag model's start error
    in the thrust (mass rows) or the torques (rotation rows)."""

    time_s: float
    """The first period that ends at or after this time (samples' clock) is the first row."""
    channels: tuple[int, ...] | slice
    offset_slots: tuple[int, ...]
    mass_window: bool
    """The open window's mass sums start afresh too: the rows before gave the running mass
    only (flying the nominal mass until then would cost height), and no iteration has taken
    them (the first closes a window later)."""


ROTATION_SETTLE_FILTER_TAUS = 6.0
"""After a period whose torques are not known the rotation rows wait this many time
constants 1/wf of the regression filter (its impulse response t wf^2 exp(-wf t) is then
down to 1.5 % of its peak), so that what the filter kept of that period has died out."""
_Z_CHUNK_FLOATS = _N_Z * 25
"""Pending per-period quantities folded into the window's second moments at once: 25
periods, 0.1 s at 250 Hz."""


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
        self._applied = AppliedWrench(
            nominal, nominal.time_constant_s if cfg.command_lag_s is None else cfg.command_lag_s
        )
        self._lag = self._applied.lag_s
        self._mass_warmup_s = (
            max(cfg.warmup_s, WARMUP_LAG_TAUS * self._lag)
            if cfg.mass_warmup_s is None
            else cfg.mass_warmup_s
        )
        self._k1 = float(nominal.k1_n_m_s2)
        phi0 = phi_from_parameters(nominal.mass_kg, nominal.inertia_kg_m2)
        # rows r of [Gamma_rot | U] = _row_map[r] @ z (rotation_rows is linear in z)
        alloc = self._applied.allocation_flat
        basis = [rotation_rows(tuple(e), alloc) for e in np.eye(_N_Z).tolist()]
        self._row_map = np.array(basis).T.reshape(3, _N_ROT_COLS + 1, _N_Z)
        self._row_map_gram = RowMapGram(self._row_map)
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
        self.mass = _ScalarRLS(
            float(phi0[6]), mass_forgetting(cfg), cfg.p0, cfg.min_excitation_mass
        )
        self.filter = RegressionFilter(_N_CH, cfg.filter_hz)
        self._good = phi0.copy()
        self._nominal_mass = float(nominal.mass_kg)
        self._nominal_trace = float(np.trace(nominal.inertia_kg_m2))
        self._t0: float | None = None
        self._last_t: float | None = None
        self._next_rls_t: float | None = None
        self._rejections = 0
        self._prev_state: list[float] | None = None
        self._offsets: tuple[float, ...] | None = None
        self._rotation_from = -math.inf
        self._row_starts: list[_RowsStart] = []
        """The rows still to start, earliest first (set at the first sample)."""
        self._next_row_start_s = math.inf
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
    def regression_start_s(self) -> float | None:
        """The time from which periods enter the regression, s on the samples' clock (the
        first sample's time plus ``warmup_s``; the RLS iterations run every
        ``update_period_s`` from it); None before the first sample."""
        return None if self._t0 is None else self._t0 + self.config.warmup_s

    @property
    def mass_warmup_s(self) -> float:
        """How long after its first sample the mass rows start, s (``mass_warmup_s``, or
        :data:`WARMUP_LAG_TAUS` time constants of the lag model, at least ``warmup_s``)."""
        return self._mass_warmup_s

    @property
    def mass_rows_start_s(self) -> float | None:
        """The time from which periods enter the mass rows, s on the samples' clock (the
        first sample's time plus :attr:`mass_warmup_s`); None before the first sample."""
        return None if self._t0 is None else self._t0 + self._mass_warmup_s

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
        info = mass.forgetting * mass.info + m_gg / n_win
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
        return self.mass.forgetting * self.mass.info + self._m_gg / n_win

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
            settled = t + ROTATION_SETTLE_FILTER_TAUS / self.filter.wf
            self._rotation_from = max(self._rotation_from, settled)
        last_t = self._last_t
        if last_t is None:
            dt = 0.0
            self._t0 = t
            self._mean_dt = 0.0
            self._next_rls_t = t + cfg.warmup_s + cfg.update_period_s
            # once the lag model's speeds have reached the rotors' and the first moments on
            # the unidentified belief are over (see the settings)
            delay = max(cfg.rotation_lag_settle_taus * self._lag, cfg.rotation_start_s)
            if delay > 0.0:
                self._rotation_from = max(self._rotation_from, t + delay)
            self._row_starts = sorted(
                (
                    _RowsStart(t + self._mass_warmup_s, _CH_MASS, _SLOTS_VELOCITY, True),
                    _RowsStart(t + delay, _ROTATION_CHANNELS, _SLOTS_ROTATION, False),
                ),
                key=lambda start: start.time_s,
            )
            self._next_row_start_s = self._row_starts[0].time_s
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
        (u0, u1, u2, u3, hz, h_start, m0, m1, m2, m3) = self._applied.period(
            dt, omega_rad_s, torque_flu_n_m, thrust_n
        )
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
            # The filter starts from rest here with the rates, the rotor momentum and the
            # velocity taken relative to their values at the start of this period: then the
            # filtered equations hold exactly from the first sample on (no guessed history),
            # whatever the vehicle was doing. Only the derivatives of those channels are
            # used, so the offsets change nothing else.
            self._offsets = o = (p_, q_, r_, vx_, vy_, vz_, h_start)
            self.filter.start_at_rest()
        if t >= self._next_row_start_s - 1e-9:
            o = self._start_rows(t, (p_, q_, r_, vx_, vy_, vz_, h_start))
        # the command describes the period that ends now: take the state at its middle
        mp, mq = 0.5 * (p + p_), 0.5 * (q + q_)
        sample = [
            mp - o[0], mq - o[1], 0.5 * (r + r_) - o[2],
            0.5 * (pq + pq_), 0.5 * (pr + pr_), 0.5 * (qr + qr_),
            0.5 * (pp + pp_), 0.5 * (qq + qq_), 0.5 * (rr + rr_),
            u1 - mq * hz, u2 + mp * hz, u3,
            hz - o[6],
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
            info = mass.forgetting * mass.info + m_gg / n_win
            if info <= 0.0:
                self.mass_std_now = math.inf
                return False
            good_phi = self._good
            good = float(good_phi[6])
            if m_gg / n >= cfg.running_mass_min_excitation:
                info, candidate = mass.peek_normal(m_gg / n_win, self._m_gu / n_win)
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

    def _start_rows(self, t: float, now: tuple[float, ...]) -> tuple[float, ...]:
        """Start the rows due by ``t`` (the period that ends at ``t`` is their first): their
        filter channels from rest, as the whole filter started, their offsets the values at
        this period's start (``now``, laid out as the offsets). Returns the offsets."""
        offsets = list(self._offsets or now)
        starts = self._row_starts
        while starts and starts[0].time_s <= t + 1e-9:
            start = starts.pop(0)
            for slot in start.offset_slots:
                offsets[slot] = now[slot]
            self.filter.restart_at_rest(start.channels)
            if start.mass_window:
                self._m_gg = self._m_gu = self._m_uu = 0.0
        self._next_row_start_s = starts[0].time_s if starts else math.inf
        self._offsets = tuple(offsets)
        return self._offsets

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
        return self._row_map_gram(self._zz)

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

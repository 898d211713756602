"""The filtered regression of eq (15), one control period at a time: the period's sample
(both sides of eq 15: the applied wrench along the motor lag against the measured state),
the regression filter H(s), the rows' one-time starts, and the period's filtered rows added
to the window's normal equations (:class:`~companion.identification.window.RegressionWindow`),
which the identifier's RLS iterations take (all described in
:mod:`companion.identification`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.identification.applied import AppliedWrench
from companion.identification.config import WARMUP_LAG_TAUS, IdentificationError, IdentifierConfig
from companion.identification.filter import RegressionFilter
from companion.identification.regressors import (
    RowMapGram,
    rotation_row_map,
    translation_regressor,
)
from companion.identification.window import Z_CHUNK_FLOATS, RegressionWindow
from companion.vehicle import Vehicle

# Filter channel layout (regression_sample): 0-2 the rates, 3-8 their products pq, pr, qr,
# p^2, q^2, r^2, 9-11 the torque side, 12 the rotor momentum, 13-15 the velocity, 16-18 the
# force side, 19 the constant 1 (for g e_z filtered alike), 20 the thrust U0, 21-24 the
# period's mean omega_i^2 per motor.
_CH_RATE = slice(0, 3)
_CH_H = 12
_CH_MASS = slice(13, 20)  # the mass rows' channels: velocity, force side, the constant 1
_CH_ONE = 19
_CH_THRUST = 20
_CH_OMEGA_SQ = slice(21, 25)
N_CHANNELS = 25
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

ROTATION_SETTLE_FILTER_TAUS = 6.0
"""After a period whose torques are not known the rotation rows wait this many time
constants 1/wf of the regression filter (its impulse response t wf^2 exp(-wf t) is then
down to 1.5 % of its peak), so that what the filter kept of that period has died out."""


class NonFiniteStateError(IdentificationError):
    """A period's measured state is not finite (or its kinematics could not be computed)."""


def regression_sample(
    before: tuple[float, ...],
    now: tuple[float, ...],
    wrench: tuple[float, ...],
    offsets: tuple[float, ...],
) -> list[float]:
    """Both sides of eq (15) for the control period between two measured states, before
    the regression filter: one value per filter channel.

    ``before``, ``now``: the state at the period's start and end as (p, q, r, pq, pr, qr,
    p^2, q^2, r^2 of the body rates FLU, v NWU, the thrust axis G(eta) e_z, F_res of eq 8);
    the state side is the mean of the two ends, so that it describes the interval the
    command does. ``wrench``: the period's applied wrench along the motor lag, (U0, U1, U2,
    U3, h at the end and at the start, mean omega_i^2) of
    :meth:`~companion.identification.applied.AppliedWrench.period`. ``offsets``: the rates,
    the velocity and the rotor momentum h the filter started from (only their derivatives
    are used).

    Rotation: the rates (the filter gives their derivative), their products, the torque side
    U - Omega x h (h along z) and h (for -dh/dt); translation: the velocity, the force side
    G(eta) U0 - F_res and the constant 1 (for g e_z); U0 and omega_i^2 for the actuation
    columns.
    """
    (p_, q_, r_, pq_, pr_, qr_, pp_, qq_, rr_,
     vx_, vy_, vz_, r02_, r12_, r22_, fx_, fy_, fz_) = before  # fmt: skip
    (p, q, r, pq, pr, qr, pp, qq, rr, vx, vy, vz, r02, r12, r22, fx, fy, fz) = now
    (u0, u1, u2, u3, hz, _, m0, m1, m2, m3) = wrench
    o = offsets
    mp, mq = 0.5 * (p + p_), 0.5 * (q + q_)
    return [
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


@dataclass(frozen=True)
class _RowsStart:
    """A one-time start of a block's rows after the regression's (see
    :meth:`Regression._start_rows`): once the lag model has converged for the mass rows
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


class Regression:
    """The regression's per-period path, from the measured state and the commanded rotor
    speeds to the window's normal equations.

    :meth:`add_period` builds the period's sample (:func:`regression_sample`), filters it,
    and adds its rows to :attr:`window`: the mass rows every period from ``mass_warmup_s`` on
    (before, from ``warmup_s``, they feed the running mass only), the rotation rows from the
    rotation start on, except for the filter's settling after a period whose torques are not
    known.
    """

    def __init__(self, nominal: Vehicle, config: IdentifierConfig) -> None:
        cfg = config
        self.config = cfg
        self._g = float(nominal.gravity_m_s2)
        self.applied = AppliedWrench(
            nominal, nominal.time_constant_s if cfg.command_lag_s is None else cfg.command_lag_s
        )
        # rows r of [Gamma_rot | U] = L[r] @ z (rotation_rows is linear in z)
        row_map = rotation_row_map(self.applied.allocation_flat)
        self.window = RegressionWindow(RowMapGram(row_map))
        """The open window's normal equations (the identifier's iterations reset it)."""
        lag = self.applied.lag_s
        self.mass_warmup_s = (
            max(cfg.warmup_s, WARMUP_LAG_TAUS * lag)
            if cfg.mass_warmup_s is None
            else cfg.mass_warmup_s
        )
        """How long after its first sample the mass rows start, s."""
        # the rotation rows wait for the lag model's speeds to reach the rotors' and for
        # the first moments on the unidentified belief to be over (see the settings)
        self._rotation_delay_s = max(cfg.rotation_lag_settle_taus * lag, cfg.rotation_start_s)
        self.filter = RegressionFilter(N_CHANNELS, cfg.filter_hz)
        self.t0_s: float | None = None
        """The first sample's time, s on the samples' clock (None before it)."""
        self.mean_dt_s = 0.0
        """The control period, s, a running mean (0 before the second sample)."""
        self.mass_samples = 0
        """Control periods that have entered the mass rows so far."""
        self._last_t: float | None = None
        self._prev_state: tuple[float, ...] | None = None
        self._offsets: tuple[float, ...] | None = None
        self._rotation_from = -math.inf
        self._row_starts: list[_RowsStart] = []
        """The rows still to start, earliest first (set at the first sample)."""
        self._next_row_start_s = math.inf

    def add_period(
        self,
        t_s: float,
        kin: tuple[float, ...] | None,
        torque_flu_n_m: np.ndarray,
        thrust_n: float,
        omega_rad_s: np.ndarray | list[float],
        rotation_known: bool,
    ) -> bool:
        """Feed the period that ends at ``t_s`` (s): ``kin`` the state then
        (:func:`companion.model.state_kinematics`, None if it could not be computed), the
        wrench and rotor speeds commanded over it. True when its rows entered the window;
        raises :class:`NonFiniteStateError` for a state that is not finite."""
        cfg = self.config
        if not rotation_known:
            settled = t_s + ROTATION_SETTLE_FILTER_TAUS / self.filter.wf
            self._rotation_from = max(self._rotation_from, settled)
        last_t = self._last_t
        if last_t is None:
            dt = 0.0
            self.t0_s = t_s
            self.mean_dt_s = 0.0
            delay = self._rotation_delay_s
            if delay > 0.0:
                self._rotation_from = max(self._rotation_from, t_s + delay)
            self._row_starts = sorted(
                (
                    _RowsStart(t_s + self.mass_warmup_s, _CH_MASS, _SLOTS_VELOCITY, True),
                    _RowsStart(t_s + delay, _ROTATION_CHANNELS, _SLOTS_ROTATION, False),
                ),
                key=lambda start: start.time_s,
            )
            self._next_row_start_s = self._row_starts[0].time_s
        else:
            dt = t_s - last_t
            if not dt > 0.0:
                return False
            mean_dt = self.mean_dt_s
            self.mean_dt_s = dt if mean_dt == 0.0 else 0.9 * mean_dt + 0.1 * dt
        self._last_t = t_s
        if kin is None:
            raise NonFiniteStateError("non-finite state")
        (_, _, _, vx, vy, vz, phi_e, theta_e, psi_e, p, q, r,
         _, _, _, _, r02, r12, r22, fx, fy, fz) = kin  # fmt: skip
        isfinite = math.isfinite
        if not (isfinite(p + q + r + vx + vy + vz + phi_e + theta_e + psi_e) and isfinite(t_s)):
            raise NonFiniteStateError("non-finite state")
        if type(omega_rad_s) is not list:
            omega_rad_s = [float(w) for w in omega_rad_s]
        wrench = self.applied.period(dt, omega_rad_s, torque_flu_n_m, thrust_n)
        # state-only quantities at this instant: rates, products, velocity, thrust axis, drag
        prev = self._prev_state
        now = (p, q, r, p * q, p * r, q * r, p * p, q * q, r * r,
               vx, vy, vz, r02, r12, r22, fx, fy, fz)  # fmt: skip
        self._prev_state = now
        if prev is None or t_s - self.t0_s < cfg.warmup_s - 1e-9:
            return False
        o = self._offsets
        rows_due = t_s >= self._next_row_start_s - 1e-9
        if o is None or rows_due:
            # the offsets' values at this period's start: rates, velocity, rotor momentum
            start = (prev[0], prev[1], prev[2], prev[9], prev[10], prev[11], wrench[5])
            if o is None:
                # The filter starts from rest here with the rates, the rotor momentum and
                # the velocity taken relative to their values at the start of this period:
                # then the filtered equations hold exactly from the first sample on (no
                # guessed history), whatever the vehicle was doing. Only the derivatives of
                # those channels are used, so the offsets change nothing else.
                self._offsets = o = start
                self.filter.start_at_rest()
            if rows_due:
                o = self._start_rows(t_s, start)
        y, dy = self.filter.advance_floats(dt, regression_sample(prev, now, wrench, o))

        window = self.window
        # the mass rows, eq (15)'s translational part: the velocity's filtered derivative
        # and the constant 1 (channels 13-15, 19) against the force side (16-18)
        gx, gy, gz = translation_regressor(dy[13], dy[14], dy[15], y[_CH_ONE], self._g)
        if cfg.horizontal_mass_rows:
            window.add_mass_rows(gx, gy, gz, y[16], y[17], y[18])
        else:
            window.add_mass_rows(0.0, 0.0, gz, 0.0, 0.0, y[18])
        self.mass_samples += 1
        window.periods += 1
        if not cfg.mass_only and t_s >= self._rotation_from:
            # z of rotation_rows (its rows are built per window from sum(z z^T))
            zs = window.zs
            zs += dy[:3]
            zs += y[3:12]
            zs.append(y[11] - dy[12] if cfg.motor_reaction_torque else y[11])
            zs += y[20:25]
            if len(zs) >= Z_CHUNK_FLOATS:
                window.fold()
        return True

    def _start_rows(self, t_s: float, now: tuple[float, ...]) -> tuple[float, ...]:
        """Start the rows due by ``t_s`` (the period that ends at ``t_s`` is their first): their
        filter channels from rest, as the whole filter started, their offsets the values at
        this period's start (``now``, laid out as the offsets). Returns the offsets."""
        offsets = list(self._offsets or now)
        starts = self._row_starts
        while starts and starts[0].time_s <= t_s + 1e-9:
            start = starts.pop(0)
            for slot in start.offset_slots:
                offsets[slot] = now[slot]
            self.filter.restart_at_rest(start.channels)
            if start.mass_window:
                self.window.reset_mass()
        self._next_row_start_s = starts[0].time_s if starts else math.inf
        self._offsets = tuple(offsets)
        return self._offsets

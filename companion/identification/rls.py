"""Recursive least squares, eq (16)-(18), in information form: the general block and the
scalar mass block in plain floats."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from companion.identification.config import PAPER_FORGETTING, PAPER_P0, IdentificationError
from companion.identification.regressors import _N_ROT_COLS

ROWS_PER_PERIOD = 3.0
"""Rows of a block per control period (x, y, z; roll, pitch, yaw): the residual variances
kept are per row of the averaged rows."""


def normal_residual(aug: np.ndarray, phi: np.ndarray) -> float:
    """||U - G Phi||^2 of rows from their augmented normal equations ``aug`` =
    [G | U]^T [G | U]: w^T aug w with w = (-Phi, 1), floored at 0 (rounding)."""
    w = np.append(-phi, 1.0)
    return max(float(w @ aug @ w), 0.0)


def scalar_normal_residual(gg: float, gu: float, uu: float, phi: float) -> float:
    """:func:`normal_residual` of one parameter in plain floats: sum (u - g phi)^2 =
    sum u^2 - 2 phi sum g u + phi^2 sum g^2, floored at 0 (rounding)."""
    return max(uu - 2.0 * phi * gu + phi * phi * gg, 0.0)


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


class ScalarRLS:
    """The mass block: :meth:`RecursiveLeastSquares.update_normal` for one parameter in
    plain floats (its state is read every control period by the running mass estimate);
    a test pins the two equal. The trace bound of one parameter is a floor on P^-1: the
    information stays positive (>= 1/p0), and so does every one :meth:`peek_normal` gives."""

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
        self.residual_var = scalar_normal_residual(gg, gu, uu, self.phi) / ROWS_PER_PERIOD
        return True

    def peek_normal(self, gg: float, gu: float) -> tuple[float, float]:
        """The iteration :meth:`update_normal` would make now (eq 16-17), not applied: its
        information P^-1 and estimate, (info, phi). No excitation gate and no trace floor:
        the running mass asks it every control period of the open window."""
        info = self.forgetting * self.info + gg
        return info, self.phi + (gu - gg * self.phi) / info

    @property
    def P(self) -> float:
        return 1.0 / self.info

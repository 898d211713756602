"""The RLS window's normal equations: the filtered rows of eq (15) of every control period
since the last iteration, summed into the G^T G, G^T U, U^T U that eq (16)-(18) take in
information form (:meth:`~companion.identification.rls.RecursiveLeastSquares.update_normal`).

The mass block sums its translational rows' terms as plain floats
(:meth:`RegressionWindow.add_mass_rows`); the rotation block keeps the period's 18 filtered
quantities z of :func:`~companion.identification.regressors.rotation_rows` and sums z z^T,
from which the rows' normal equations follow through the row map (the rows are linear in
z)."""

from __future__ import annotations

import numpy as np

from companion.identification.regressors import ROTATION_Z_PER_PERIOD, RowMapGram

Z_CHUNK_FLOATS = ROTATION_Z_PER_PERIOD * 25
"""Pending per-period quantities folded into the window's second moments at once: 25
periods, 0.1 s at 250 Hz."""


class RegressionWindow:
    """The normal equations of the rows since the last RLS iteration (the open window).

    ``gg``, ``gu``, ``uu``: the mass block's sums (:meth:`add_mass_rows`); ``periods``:
    control periods in the window; ``zs``: the rotation rows' z of the periods not folded
    into sum(z z^T) yet, 18 floats per period appended by the caller, folded every
    :data:`Z_CHUNK_FLOATS` (one product per 25 periods, so that no single period carries the
    whole window's conversion to an array).
    """

    __slots__ = ("_gram", "_zz", "gg", "gu", "periods", "uu", "zs")

    def __init__(self, row_map_gram: RowMapGram) -> None:
        self._gram = row_map_gram
        self.reset()

    def reset(self) -> None:
        """An empty window (after an iteration)."""
        self.periods = 0
        self.reset_mass()
        self.zs: list[float] = []
        self._zz = np.zeros((ROTATION_Z_PER_PERIOD, ROTATION_Z_PER_PERIOD))

    def reset_mass(self) -> None:
        """The mass block's sums afresh (its rows start: what came before is not kept)."""
        self.gg = 0.0
        self.gu = 0.0
        self.uu = 0.0

    def add_mass_rows(
        self, gx: float, gy: float, gz: float, ux: float, uy: float, uz: float
    ) -> None:
        """Add one period's translational rows of eq (15) (regressor ``g*`` of
        :func:`~companion.identification.regressors.translation_regressor`, U ``u*``; rows x,
        y, z) to the mass block's normal equations, eq (16)-(18) in information form:
        Gamma^T Gamma, Gamma^T U, U^T U. A row left out of the regression is passed as a zero
        row (it adds exactly nothing)."""
        self.gg += gx * gx + gy * gy + gz * gz
        self.gu += gx * ux + gy * uy + gz * uz
        self.uu += ux * ux + uy * uy + uz * uz

    def fold(self) -> None:
        """Add the pending periods' z z^T to the window's sum."""
        if self.zs:
            z = np.array(self.zs).reshape(-1, ROTATION_Z_PER_PERIOD)
            self._zz += z.T @ z
            self.zs = []

    def rotation_normal_equations(self) -> np.ndarray:
        """[Gamma_rot | U]^T [Gamma_rot | U] summed over the window (14x14: the inertia's six
        columns, the seven actuation columns, U): sum over the three rows r of
        L_r (sum z z^T) L_r^T."""
        self.fold()
        return self._gram(self._zz)

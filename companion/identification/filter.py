"""The regression filter H(s) = wf^2 / (s + wf)^2 of both sides of eq (15)."""

from __future__ import annotations

import math

import numpy as np

from companion.identification.config import IdentificationError

_dot = np.dot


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
        """The zero-order-hold step of the double pole at -wf in closed form: the rows
        (y, dy) of exp([[0, 1, 0], [-wf^2, -2 wf, wf^2], [0, 0, 0]] dt). (A matrix
        exponential costs more, and scipy's wakes the BLAS threads, which then spin: the
        period changes whenever a tick is missed or a state left unanswered.)"""
        wf = self.wf
        wt = wf * dt_s
        e = math.exp(-wt)
        self._coef = np.array(
            [
                [e * (1.0 + wt), e * dt_s, 1.0 - e * (1.0 + wt)],
                [-e * wf * wt, e * (1.0 - wt), e * wf * wt],
            ]
        )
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

    def restart_at_rest(self, channels: slice | tuple[int, ...]) -> None:
        """:meth:`start_at_rest` for some channels only: their state zeroed, the others'
        kept."""
        self._bufs[self._cur][:2, channels] = 0.0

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

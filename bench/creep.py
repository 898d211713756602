"""FSR creep, measured on a dwell and taken out of a sweep: pure least squares on numbers.

An FSR-402 under a constant load reads a slowly rising force (creep, the datasheet's
"drift"); the rig's sensor model is first order: the reading is the force plus
``kappa * L(t)``, ``L`` the force low-passed with time constant ``tau``. Within one
up-and-down sweep ``L`` moves with the curve's own levels and the hysteresis branch, so a
creep term fitted there is not told apart from them. A dwell (the motor held at one PWM
for about a time constant, :attr:`bench.sweep.SweepSettings.dwell_s`) holds the force
constant: every change of the reading then is creep, and ``kappa`` and ``tau`` follow from
it alone. With them the creep every reading of the run carried follows from the run's own
force history (:func:`creep_n`).

Times are board seconds (those of the sweep log), forces newtons relative to the run's
opening tare.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.errors import CalibrationError

DWELL_SKIP_FRACTION = 0.05
"""The start of a dwell is left out of the creep fit: the motor's lag and the ramp's end."""
TAU_GRID_PER_DWELL = np.geomspace(0.05, 20.0, 61)
"""Creep time constants tried, as multiples of the dwell's length."""
MIN_DWELL_SAMPLES = 20
MIN_DWELL_FORCE_N = 0.05


@dataclass(frozen=True)
class CreepFit:
    """The creep of one motor's sensors: ``kappa`` (reading per unit of low-passed force),
    ``tau_s`` (board s) and the RMS residual of the dwell (N)."""

    kappa: float
    tau_s: float
    residual_rms_n: float
    step_share: float | None = None
    """What share of the sweep's step means was creep (set by :func:`bench.sweep_rows.measure_creep`)."""

    def to_dict(self) -> dict:
        """JSON-ready form (units in the keys)."""
        return {
            "kappa": self.kappa,
            "tau_s": self.tau_s,
            "residual_rms_n": self.residual_rms_n,
            "step_share_pct": None if self.step_share is None else 100 * self.step_share,
        }


def low_passed(t_s: np.ndarray, force_n: np.ndarray, tau_s: float) -> np.ndarray:
    """``L`` at every sample: the first-order low pass of ``force_n`` (each value held
    until the next sample), starting from 0 at the first."""
    out = np.zeros(force_n.size)
    alpha = 1.0 - np.exp(-np.diff(t_s) / tau_s)
    level = 0.0
    for k in range(1, force_n.size):
        level += alpha[k - 1] * (force_n[k - 1] - level)
        out[k] = level
    return out


def _dwell_samples(t_s: np.ndarray, force_n: np.ndarray, dwell: np.ndarray) -> np.ndarray:
    """The dwell's samples the fit uses (its start left out); :class:`CalibrationError` if
    the dwell is too short or without thrust."""
    idx = np.flatnonzero(dwell)
    if idx.size < MIN_DWELL_SAMPLES:
        raise CalibrationError(f"a creep dwell needs {MIN_DWELL_SAMPLES} samples, got {idx.size}")
    length_s = float(t_s[idx[-1]] - t_s[idx[0]])
    use = idx[t_s[idx] >= t_s[idx[0]] + DWELL_SKIP_FRACTION * length_s]
    if length_s <= 0 or np.mean(force_n[use]) < MIN_DWELL_FORCE_N:
        raise CalibrationError("the creep dwell has no thrust to measure creep on")
    return use


def fit_creep(runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[CreepFit]:
    """``kappa`` per run and one ``tau`` (the sensors are of one kind) from runs of
    readings ``(t_s, force_n, dwell)``: board times, N over the run's opening tare, and
    the dwell's samples marked. On every dwell, after :data:`DWELL_SKIP_FRACTION`,
    ``force = F + kappa * L_tau`` by least squares; ``tau`` on a grid, the one with the
    least summed squares."""
    data = []
    for t_s, force_n, dwell in runs:
        t_s, force_n = np.asarray(t_s, dtype=float), np.asarray(force_n, dtype=float)
        use = _dwell_samples(t_s, force_n, np.asarray(dwell, dtype=bool))
        data.append((t_s[: use[-1] + 1], force_n[: use[-1] + 1], use))  # history up to its end
    length_s = float(np.median([t[use[-1]] - t[use[0]] for t, _, use in data]))
    best: tuple[float, list[CreepFit]] | None = None
    for tau_s in TAU_GRID_PER_DWELL * length_s:
        total, fits = 0.0, []
        for t_s, force_n, use in data:
            design = np.column_stack([np.ones(use.size), low_passed(t_s, force_n, tau_s)[use]])
            coef, *_ = np.linalg.lstsq(design, force_n[use], rcond=None)
            res = force_n[use] - design @ coef
            total += float(res @ res)
            rms = float(np.sqrt(np.mean(res**2)))
            fits.append(CreepFit(kappa=float(coef[1]), tau_s=float(tau_s), residual_rms_n=rms))
        if best is None or total < best[0]:
            best = (total, fits)
    assert best is not None
    return best[1]


def creep_n(t_s: np.ndarray, force_n: np.ndarray, fit: CreepFit) -> np.ndarray:
    """The creep every reading of the run carried (N), to subtract from it."""
    return fit.kappa * low_passed(np.asarray(t_s, float), np.asarray(force_n, float), fit.tau_s)

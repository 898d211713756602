"""FSR-402 force sensors: a behavioural model, the voltage divider and ADC, and calibration.

Pure functions: forces in newtons, resistances in ohms, ADC readings in counts, time steps
in seconds as inputs; randomness only from a passed ``numpy.random.Generator``.

The model follows the Interlink FSR-402 datasheet: above a switch-like turn-on force
(about 0.2 N) the resistance falls as a power law of force, ``R = R1 * (F / 1 N)^-beta``,
until it saturates; below turn-on it is over 10 MOhm. On top of that:

- hysteresis: a rate-independent memory ``m`` in [-1, 1] that moves towards -1 while the
  force rises and +1 while it falls (by ``dF / hysteresis_force_n``); the sensor "feels"
  ``F * (1 + hysteresis * m / 2)``, so loading reads low and unloading high, and the loop
  closes at the turning points;
- creep: a first-order state that drifts towards ``creep * F`` with time constant
  ``creep_tau_s`` (a slow rise of the reading under constant load);
- noise: multiplicative resistance noise (repeatability) per reading;
- part-to-part spread of ``R1`` and ``beta`` (about 6 %).

The divider puts the FSR on the supply side and the measurement resistor ``R_M`` to ground:
``Vout = Vcc * R_M / (R_M + R_FSR)``, so ``R_FSR = R_M * (ADC_max / ADC - 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.errors import CalibrationError

GRAVITY_M_S2 = 9.80665
ADC_MAX_10BIT = 1023
TURN_ON_FORCE_N = 0.2
R_OPEN_OHM = 1.0e7
R_SATURATION_OHM = 250.0
R_AT_1N_OHM = 8000.0
"""Typical FSR-402 resistance at 1 N (about 100 g)."""
EXPONENT = 0.9
PART_SPREAD = 0.06
HYSTERESIS = 0.10
HYSTERESIS_FORCE_N = 0.03
CREEP = 0.02
CREEP_TAU_S = 60.0
NOISE_REL = 0.01
ADC_NOISE_LSB = 0.5


@dataclass(frozen=True)
class FsrParams:
    """Parameters of a set of sensors (arrays, one entry per sensor)."""

    r_at_1n_ohm: np.ndarray
    exponent: np.ndarray
    turn_on_n: float = TURN_ON_FORCE_N
    r_open_ohm: float = R_OPEN_OHM
    r_saturation_ohm: float = R_SATURATION_OHM
    hysteresis: float = HYSTERESIS
    hysteresis_force_n: float = HYSTERESIS_FORCE_N
    creep: float = CREEP
    creep_tau_s: float = CREEP_TAU_S
    noise_rel: float = NOISE_REL

    @property
    def count(self) -> int:
        """Number of sensors."""
        return int(self.r_at_1n_ohm.size)


@dataclass(frozen=True)
class FsrState:
    """Memory of a set of sensors: hysteresis state, creep state, last force (N)."""

    memory: np.ndarray
    creep_n: np.ndarray
    force_n: np.ndarray


def sample_fsr_params(
    rng: np.random.Generator, count: int, spread: float = PART_SPREAD, **overrides: float
) -> FsrParams:
    """``count`` sensors drawn with part-to-part spread (relative, one sigma)."""
    r1 = R_AT_1N_OHM * (1.0 + spread * rng.standard_normal(count))
    beta = EXPONENT * (1.0 + 0.5 * spread * rng.standard_normal(count))
    return FsrParams(r_at_1n_ohm=np.clip(r1, 1000.0, None), exponent=beta, **overrides)


def initial_state(count: int) -> FsrState:
    """Unloaded sensors that were last loaded (memory at the loading end)."""
    return FsrState(memory=-np.ones(count), creep_n=np.zeros(count), force_n=np.zeros(count))


def fsr_step(params: FsrParams, state: FsrState, force_n: np.ndarray, dt_s: float) -> FsrState:
    """Advance the sensors' memory to the applied forces ``force_n`` after ``dt_s`` seconds."""
    force = np.maximum(np.asarray(force_n, dtype=float), 0.0)
    memory = np.clip(state.memory - (force - state.force_n) / params.hysteresis_force_n, -1, 1)
    if params.creep > 0 and dt_s > 0:
        alpha = 1.0 - np.exp(-dt_s / params.creep_tau_s)
        creep = state.creep_n + alpha * (params.creep * force - state.creep_n)
    else:
        creep = state.creep_n
    return FsrState(memory=memory, creep_n=creep, force_n=force)


def felt_force_n(params: FsrParams, state: FsrState) -> np.ndarray:
    """The force the sensing film responds to, after hysteresis and creep (N)."""
    return state.force_n * (1.0 + 0.5 * params.hysteresis * state.memory) + state.creep_n


def resistance_ohm(params: FsrParams, felt_n: np.ndarray) -> np.ndarray:
    """Noise-free sensor resistance for a felt force (ohm)."""
    felt = np.asarray(felt_n, dtype=float)
    on = felt >= params.turn_on_n
    law = params.r_at_1n_ohm * np.power(np.maximum(felt, 1e-9), -params.exponent)
    law = np.maximum(law, params.r_saturation_ohm)
    return np.where(on, np.minimum(law, params.r_open_ohm), params.r_open_ohm)


def noisy_resistance_ohm(
    params: FsrParams, state: FsrState, rng: np.random.Generator
) -> np.ndarray:
    """One reading of the sensors' resistance, with repeatability noise (ohm)."""
    r = resistance_ohm(params, felt_force_n(params, state))
    return r * np.exp(params.noise_rel * rng.standard_normal(r.shape))


def divider_adc(
    r_fsr_ohm: np.ndarray,
    r_m_ohm: float,
    rng: np.random.Generator | None = None,
    adc_max: int = ADC_MAX_10BIT,
    noise_lsb: float = ADC_NOISE_LSB,
) -> np.ndarray:
    """ADC counts of ``Vout = Vcc * R_M / (R_M + R_FSR)`` on an ``adc_max``-count converter."""
    counts = adc_max * r_m_ohm / (r_m_ohm + np.asarray(r_fsr_ohm, dtype=float))
    if rng is not None and noise_lsb > 0:
        counts = counts + noise_lsb * rng.standard_normal(counts.shape)
    return np.clip(np.rint(counts), 0, adc_max).astype(int)


def resistance_from_adc(adc: np.ndarray, r_m_ohm: float, adc_max: int) -> np.ndarray:
    """``R_FSR = R_M * (ADC_max / ADC - 1)`` in ohm; ``inf`` for a zero reading."""
    adc = np.asarray(adc, dtype=float)
    with np.errstate(divide="ignore"):
        r = r_m_ohm * (adc_max / adc - 1.0)
    return np.where(adc > 0, np.maximum(r, 0.0), np.inf)


@dataclass(frozen=True)
class PowerLawFit:
    """``log F = log_a + b * log R`` for one sensor (F in N, R in ohm)."""

    log_a: float
    b: float
    residual_rms_rel: float
    """RMS of the relative force residual over the calibration points."""
    hysteresis_rel: float
    """Largest relative force difference between unloading and loading at the same load."""
    n_points: int
    r_max_ohm: float
    """Largest resistance seen loaded: readings above it are treated as no force."""

    def force_n(self, resistance: np.ndarray) -> np.ndarray:
        """Force (N) for resistances (ohm); 0 above the turn-on resistance."""
        r = np.asarray(resistance, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.exp(self.log_a + self.b * np.log(r))
        return np.where(np.isfinite(r) & (r <= 2.0 * self.r_max_ohm), f, 0.0)


def _read(coef: np.ndarray, log_r: np.ndarray) -> np.ndarray:
    return np.exp(coef[0] + coef[1] * log_r)


def fit_power_law(
    force_n: np.ndarray, resistance: np.ndarray, loading: np.ndarray | None = None
) -> PowerLawFit:
    """Least squares of log F against log R over the points above turn-on.

    ``loading`` marks each point as measured while the load rose (True) or fell (False);
    with both present the hysteresis is reported.
    """
    force = np.asarray(force_n, dtype=float)
    r = np.asarray(resistance, dtype=float)
    use = (force > 0) & np.isfinite(r) & (r > 0) & (r < 0.5 * R_OPEN_OHM)
    if use.sum() < 3:
        raise CalibrationError(
            f"a power law needs 3 loaded points above turn-on, got {int(use.sum())}"
        )
    x, y = np.log(r[use]), np.log(force[use])
    flags = np.asarray(loading, dtype=bool)[use] if loading is not None else np.ones(x.size, bool)
    both = bool(flags.sum() >= 2 and (~flags).sum() >= 2)
    # With both branches, a branch term (+-1) keeps the law in the middle of the loop, so
    # that the unequal number of rising and falling points does not tilt it.
    cols = [np.ones_like(x), x] + ([np.where(flags, -1.0, 1.0)] if both else [])
    design = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    rel = (np.exp(design @ coef) - force[use]) / force[use]
    hyst = 0.0
    f_used = force[use]
    for load in np.unique(f_used):
        up = (f_used == load) & flags
        down = (f_used == load) & ~flags
        if up.any() and down.any():
            # The force the law reads on each branch, relative to the true load.
            hyst = max(hyst, abs(_read(coef, x[down]).mean() - _read(coef, x[up]).mean()) / load)
    # The fitted law is the geometric mean of the branches, F sqrt(1 - h^2) for branches
    # F (1 -+ h); the sweep averages its rising and falling steps arithmetically, so the law
    # is moved to F: log a + log cosh(branch), as 1 - tanh^2 = 1 / cosh^2.
    log_a = float(coef[0] - np.log(np.cosh(coef[2]))) if both else float(coef[0])
    return PowerLawFit(
        log_a=log_a,
        b=float(coef[1]),
        residual_rms_rel=float(np.sqrt(np.mean(rel**2))),
        hysteresis_rel=float(hyst),
        n_points=int(use.sum()),
        r_max_ohm=float(r[use].max()),
    )

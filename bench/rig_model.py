"""Physics of the virtual thrust rig: motors, how their thrust loads the FSRs, the readings.

Pure core: states in, states out, time steps (seconds) and a ``numpy.random.Generator``
passed in. The shell that serves it over a pseudo-terminal is :mod:`bench.rig`.

Geometry: each motor sits on its own station, mounted so that its thrust presses a plate on
``sensors_per_motor`` FSR-402 pucks (the plate's weight is a preload that keeps the
sensors above turn-on); the thrust is shared between the pucks by the plate's geometry
(``share``). In known-load mode the plates are lifted off and a calibration mass sits on
every puck instead.

Motors follow the thrust curves of a vehicle file's truth (which flatten towards
2000 us), with a first-order lag (time constant from the file, spread per motor). They give
no thrust when disarmed or at or below the minimum PWM. Rpm follows from ``F = k2 omega^2``
and the yaw torque from ``Q = (k1/k2) F`` with the file's k1 and k2: the rig's motors are
the vehicle's motors that the SITL flies (the file gives them one k1 and one k2; a spread
invented here would make the bench measure other motors than the ones that fly). The
current follows an ``F^1.5`` law and the battery voltage its internal resistance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from bench import fsr
from companion.vehicle import Vehicle

R_MEASURE_OHM = 10000
SENSORS_PER_MOTOR = 2
PRELOAD_N = 0.5
"""Mean plate weight on each puck (N)."""
SHARE_SPREAD = 0.05
TAU_SPREAD = 0.10
IDLE_CURRENT_A = 0.3
CURRENT_PER_N15_A = 1.1
BATTERY_V = 12.6
BATTERY_R_OHM = 0.05
RPM_NOISE_REL = 0.003
TORQUE_NOISE_REL = 0.01
CURRENT_NOISE_A = 0.02
PWM_GRID_US = tuple(range(1100, 2001, 100))
"""The grid the machine-readable outputs use (1100, 1200, ..., 2000 us)."""


@dataclass(frozen=True)
class RigTruth:
    """Everything fixed about one virtual rig (per motor arrays have ``motors`` entries)."""

    curve_pwm_us: tuple[np.ndarray, ...]
    curve_thrust_n: tuple[np.ndarray, ...]
    pwm_min_us: float
    pwm_max_us: float
    tau_s: np.ndarray
    k2_n_s2: np.ndarray
    torque_ratio_m: np.ndarray
    share: np.ndarray
    """motors x sensors_per_motor: fraction of the thrust on each puck (rows sum to 1)."""
    preload_n: np.ndarray
    """motors x sensors_per_motor: plate weight on each puck (N)."""
    sensors: fsr.FsrParams
    r_m_ohm: int = R_MEASURE_OHM
    adc_max: int = fsr.ADC_MAX_10BIT

    @property
    def motors(self) -> int:
        """Number of motors."""
        return len(self.curve_pwm_us)

    @property
    def sensors_per_motor(self) -> int:
        """Pucks under each motor's plate."""
        return int(self.share.shape[1])

    def static_thrust_n(self, motor: int, pwm_us: float | np.ndarray) -> float | np.ndarray:
        """Steady thrust (N) of motor ``motor`` (1-based) at a PWM, armed."""
        i = motor - 1
        thrust = np.interp(pwm_us, self.curve_pwm_us[i], self.curve_thrust_n[i])
        return np.where(np.asarray(pwm_us) > self.pwm_min_us, thrust, 0.0)

    def truth_grid_n(self) -> dict[str, list[float]]:
        """Per motor ("1".."4") thrust (N) at :data:`PWM_GRID_US`."""
        return {
            str(m): [float(self.static_thrust_n(m, p)) for p in PWM_GRID_US]
            for m in range(1, self.motors + 1)
        }


def make_rig_truth(
    vehicle: Vehicle,
    rng: np.random.Generator,
    sensors_per_motor: int = SENSORS_PER_MOTOR,
    r_m_ohm: int = R_MEASURE_OHM,
    **fsr_overrides: float,
) -> RigTruth:
    """A rig for the vehicle's motors, its per-part spreads drawn from ``rng``."""
    n = len(vehicle.motors)
    raw_share = 1.0 + SHARE_SPREAD * rng.standard_normal((n, sensors_per_motor))
    share = raw_share / raw_share.sum(axis=1, keepdims=True)
    preload = PRELOAD_N * (1.0 + 0.1 * rng.standard_normal((n, sensors_per_motor)))
    return RigTruth(
        curve_pwm_us=tuple(np.array(m.curve.pwm_us, dtype=float) for m in vehicle.motors),
        curve_thrust_n=tuple(np.array(m.curve.thrust_n, dtype=float) for m in vehicle.motors),
        pwm_min_us=vehicle.pwm_min_us,
        pwm_max_us=vehicle.pwm_max_us,
        tau_s=vehicle.time_constant_s * (1.0 + TAU_SPREAD * rng.uniform(-1, 1, n)),
        k2_n_s2=np.full(n, vehicle.k2_n_s2),
        torque_ratio_m=np.full(n, vehicle.k1_n_m_s2 / vehicle.k2_n_s2),
        share=share,
        preload_n=np.clip(preload, 0.3, None),
        sensors=fsr.sample_fsr_params(rng, n * sensors_per_motor, **fsr_overrides),
        r_m_ohm=r_m_ohm,
    )


@dataclass(frozen=True)
class RigState:
    """Dynamic state: each motor's thrust (N) and the sensors' memory."""

    thrust_n: np.ndarray
    sensors: fsr.FsrState


@dataclass(frozen=True)
class Reading:
    """One sample of the rig: raw ADC counts of every puck and the optional channels."""

    adc: tuple[int, ...]
    rpm: int
    voltage_mv: int
    current_ma: int
    torque_unm: int


def initial_rig_state(truth: RigTruth) -> RigState:
    """Motors stopped, plates resting on the pucks (which have settled under them)."""
    state = RigState(np.zeros(truth.motors), fsr.initial_state(truth.sensors.count))
    forces = sensor_forces_n(truth, state.thrust_n, None)
    return replace(state, sensors=fsr.fsr_step(truth.sensors, state.sensors, forces, 0.0))


def sensor_forces_n(truth: RigTruth, thrust_n: np.ndarray, load_g: float | None) -> np.ndarray:
    """Force on every puck (N), motor after motor; a calibration mass replaces the plates."""
    if load_g is not None:
        return np.full(truth.sensors.count, load_g * 1e-3 * fsr.GRAVITY_M_S2)
    per_station = truth.preload_n + truth.share * np.asarray(thrust_n)[:, None]
    return per_station.ravel()


def advance(
    truth: RigTruth,
    state: RigState,
    pwm_us: np.ndarray,
    armed: bool,
    dt_s: float,
    load_g: float | None = None,
) -> RigState:
    """The state ``dt_s`` seconds later under constant commands (exact first-order step)."""
    target = np.array(
        [truth.static_thrust_n(m + 1, pwm_us[m]) if armed else 0.0 for m in range(truth.motors)]
    )
    alpha = 1.0 - np.exp(-dt_s / truth.tau_s) if dt_s > 0 else np.zeros(truth.motors)
    thrust = state.thrust_n + alpha * (target - state.thrust_n)
    forces = sensor_forces_n(truth, thrust, load_g)
    return RigState(thrust, fsr.fsr_step(truth.sensors, state.sensors, forces, dt_s))


def read(truth: RigTruth, state: RigState, motor: int, rng: np.random.Generator) -> Reading:
    """A noisy reading: every puck's ADC, and rpm/voltage/current/torque of ``motor``."""
    r = fsr.noisy_resistance_ohm(truth.sensors, state.sensors, rng)
    adc = fsr.divider_adc(r, truth.r_m_ohm, rng, truth.adc_max)
    if motor < 1:
        return Reading(tuple(int(a) for a in adc), 0, int(BATTERY_V * 1000), 0, 0)
    i = motor - 1
    thrust = max(float(state.thrust_n[i]), 0.0)
    omega = np.sqrt(thrust / truth.k2_n_s2[i])
    rpm = omega * 60.0 / (2 * np.pi) * (1.0 + RPM_NOISE_REL * rng.standard_normal())
    current = (IDLE_CURRENT_A if thrust > 0 else 0.0) + CURRENT_PER_N15_A * thrust**1.5
    current += CURRENT_NOISE_A * rng.standard_normal()
    voltage = BATTERY_V - BATTERY_R_OHM * current
    torque = truth.torque_ratio_m[i] * thrust * (1.0 + TORQUE_NOISE_REL * rng.standard_normal())
    return Reading(
        adc=tuple(int(a) for a in adc),
        rpm=max(round(float(rpm)), 0),
        voltage_mv=round(float(voltage) * 1000),
        current_ma=max(round(float(current) * 1000), 0),
        torque_unm=max(round(float(torque) * 1e6), 0),
    )

"""Force-sensor calibration: known loads up and down, a power law per sensor, stored as JSON.

The pure part (:func:`load_schedule`, :func:`fit_calibration`, :class:`SensorCalibration`)
turns mean ADC counts at known loads into one ``log F = log_a + b log R`` law per sensor,
for the rig's measurement resistor (``R = R_M * (ADC_max / ADC - 1)``). The shell
(:func:`run_sensor_cal`) drives the rig: a rig with a load changer (the virtual one) applies
each mass on request; on a manual rig the user is asked to place it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.client import BenchClient
from bench.errors import CalibrationError
from bench.fsr import GRAVITY_M_S2, PowerLawFit, fit_power_law, resistance_from_adc

CAL_SCHEMA = "bench-sensor-cal/1"
DEFAULT_LOADS_G = (50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 350.0)
DEFAULT_SETTLE_S = 1.0
DEFAULT_AVERAGE_S = 1.0


@dataclass(frozen=True)
class SensorCalibration:
    """One power law per force sensor (index order = the samples' ADC order)."""

    r_m_ohm: int
    adc_max: int
    fits: tuple[PowerLawFit, ...]
    loads_g: tuple[float, ...] = ()

    def forces_n(self, adc: Sequence[int]) -> np.ndarray:
        """Force on each sensor (N) for one sample's ADC counts."""
        r = resistance_from_adc(np.asarray(adc), self.r_m_ohm, self.adc_max)
        return np.array([fit.force_n(r[i]) for i, fit in enumerate(self.fits)], dtype=float)

    def station_force_n(self, adc: Sequence[int], sensors: range) -> float:
        """Summed force (N) on the given sensors (a motor's station)."""
        forces = self.forces_n(adc)
        return float(sum(forces[i] for i in sensors))

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "schema": CAL_SCHEMA,
            "r_m_ohm": self.r_m_ohm,
            "adc_max": self.adc_max,
            "loads_g": list(self.loads_g),
            "model": "log(F_N) = log_a + b * log(R_ohm), R = R_M * (ADC_max / ADC - 1)",
            "sensors": [
                {
                    "index": i + 1,
                    "log_a": f.log_a,
                    "b": f.b,
                    "residual_rms_rel": f.residual_rms_rel,
                    "hysteresis_rel": f.hysteresis_rel,
                    "n_points": f.n_points,
                    "r_max_ohm": f.r_max_ohm,
                }
                for i, f in enumerate(self.fits)
            ],
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "sensor calibration") -> SensorCalibration:
        """Validate a parsed calibration file."""
        if not isinstance(data, dict) or data.get("schema") != CAL_SCHEMA:
            raise CalibrationError(f"{source}: not a {CAL_SCHEMA} file")
        try:
            fits = tuple(
                PowerLawFit(
                    log_a=float(s["log_a"]),
                    b=float(s["b"]),
                    residual_rms_rel=float(s["residual_rms_rel"]),
                    hysteresis_rel=float(s["hysteresis_rel"]),
                    n_points=int(s["n_points"]),
                    r_max_ohm=float(s["r_max_ohm"]),
                )
                for s in data["sensors"]
            )
            cal = cls(
                int(data["r_m_ohm"]),
                int(data["adc_max"]),
                fits,
                tuple(float(g) for g in data.get("loads_g", ())),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{source}: bad entry: {exc}") from exc
        if not fits or any(not (math.isfinite(f.log_a) and f.b < 0) for f in fits):
            raise CalibrationError(f"{source}: every sensor needs a finite law with b < 0")
        return cal


def save_calibration(cal: SensorCalibration, path: str | Path) -> None:
    """Write the calibration JSON atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(cal.to_dict(), indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def load_calibration(path: str | Path) -> SensorCalibration:
    """Read a calibration JSON; :class:`CalibrationError` says what is wrong."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not JSON: {exc}") from exc
    return SensorCalibration.from_dict(data, str(path))


def load_schedule(loads_g: Sequence[float]) -> list[tuple[float, bool]]:
    """(grams, loading) pairs: 0 g, every load rising, back down (the top once), then 0 g.

    The opening 0 g (plates and weights off) puts every sensor below turn-on, so the first
    load is reached from below, on the loading branch of the hysteresis: with the plates'
    weight (about 50 g) still on, the smallest load would be reached from above and read on
    the unloading branch. The final 0 g leaves the sensors to be loaded from zero by the
    plates, so the sweep's opening tare is on the loading branch too, as its rising steps
    are. Neither 0 g point is fitted (below turn-on)."""
    loads = sorted(float(g) for g in loads_g)
    if len(loads) < 3 or loads[0] <= 0 or len(set(loads)) != len(loads):
        raise CalibrationError(f"need at least 3 distinct positive loads, got {list(loads_g)}")
    rising = [(0.0, True)] + [(g, True) for g in loads]
    return rising + [(g, False) for g in reversed(loads[:-1])] + [(0.0, False)]


def fit_calibration(
    points: Sequence[tuple[float, bool, Sequence[float]]],
    r_m_ohm: int,
    adc_max: int,
) -> SensorCalibration:
    """Fit every sensor from (grams, loading, mean ADC per sensor) points."""
    if not points:
        raise CalibrationError("no calibration points")
    grams = np.array([pt[0] for pt in points], dtype=float)
    loading = np.array([pt[1] for pt in points], dtype=bool)
    adc = np.array([pt[2] for pt in points], dtype=float)
    force = grams * 1e-3 * GRAVITY_M_S2
    fits = []
    for i in range(adc.shape[1]):
        r = resistance_from_adc(adc[:, i], r_m_ohm, adc_max)
        try:
            fits.append(fit_power_law(force, r, loading))
        except CalibrationError as exc:
            raise CalibrationError(f"sensor {i + 1}: {exc}") from exc
    loads = tuple(sorted(set(grams[grams > 0].tolist())))
    return SensorCalibration(r_m_ohm, adc_max, tuple(fits), loads)


def _instruction(grams: float, up: bool) -> str:
    """What to ask the user to do for one point of the schedule."""
    if grams > 0:
        verb = "Add" if up else "Remove"
        return f"{verb} weights so that {grams:g} g rests on every sensor, then press Enter"
    if up:
        return "Lift the motor plates off so that 0 g rests on every sensor, then press Enter"
    return "Remove every weight, put the motor plates back, then press Enter"


def run_sensor_cal(
    client: BenchClient,
    loads_g: Sequence[float] = DEFAULT_LOADS_G,
    settle_s: float = DEFAULT_SETTLE_S,
    average_s: float = DEFAULT_AVERAGE_S,
    prompt: Callable[[str], None] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> SensorCalibration:
    """Apply each load (or prompt for it), average every sensor, fit the power laws.

    The motors stay disarmed throughout. ``prompt`` is called with an instruction when the
    rig cannot place the weights itself.
    """
    info = client.info
    if info is None:
        raise CalibrationError("the client has not completed its handshake")
    schedule = load_schedule(loads_g)
    points: list[tuple[float, bool, list[float]]] = []
    automatic = True
    try:
        for k, (grams, up) in enumerate(schedule):
            if automatic:
                automatic = client.load(grams)
            if not automatic:
                if prompt is None:
                    raise CalibrationError("the rig cannot place weights and nobody to ask")
                prompt(_instruction(grams, up))
            client.collect(settle_s)
            window = client.collect(average_s)
            if not window:
                raise CalibrationError(f"no samples at {grams:g} g")
            mean = np.mean([ts.sample.adc for ts in window], axis=0)
            points.append((grams, up, mean.tolist()))
            if progress is not None:
                progress(k + 1, len(schedule), f"{grams:g} g {'up' if up else 'down'}")
    finally:
        if automatic and client.fault is None:
            client.load(None)
    return fit_calibration(points, info.r_m_ohm, info.adc_max)

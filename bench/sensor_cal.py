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
from bench.creep import CreepFit, creep_n
from bench.errors import CalibrationError
from bench.fsr import GRAVITY_M_S2, PowerLawFit, fit_power_law, resistance_from_adc

CAL_SCHEMA = "bench-sensor-cal/1"
DEFAULT_LOADS_G = (50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 350.0)
DEFAULT_SETTLE_S = 1.0
DEFAULT_AVERAGE_S = 1.0


@dataclass(frozen=True)
class CalPoint:
    """One point of the schedule as measured: the load on every sensor, its hysteresis
    branch, every sensor's mean count, and when (board s) the load was placed and the
    averaging window's mean time: what the sensors' creep needs (:func:`felt_loads_n`)."""

    grams: float
    loading: bool
    adc: tuple[float, ...]
    placed_s: float
    averaged_s: float

    def to_dict(self) -> dict:
        """JSON-ready form (units in the keys)."""
        return {"load_g": self.grams, "loading": self.loading, "adc_counts": list(self.adc),
                "placed_s": self.placed_s, "averaged_s": self.averaged_s}  # fmt: skip


@dataclass(frozen=True)
class SensorCalibration:
    """One power law per force sensor (index order = the samples' ADC order)."""

    r_m_ohm: int
    adc_max: int
    fits: tuple[PowerLawFit, ...]
    loads_g: tuple[float, ...] = ()
    points: tuple[CalPoint, ...] = ()
    """The measured points, when the calibration was made by :func:`run_sensor_cal`."""

    def forces_n(self, adc: Sequence[int]) -> np.ndarray:
        """Force on each sensor (N) for one sample's ADC counts."""
        r = resistance_from_adc(np.asarray(adc), self.r_m_ohm, self.adc_max)
        return np.array([fit.force_n(r[i]) for i, fit in enumerate(self.fits)], dtype=float)

    def station_force_n(self, adc: Sequence[int], sensors: range) -> float:
        """Summed force (N) on the given sensors (a motor's station)."""
        forces = self.forces_n(adc)
        return float(sum(forces[i] for i in sensors))

    def station_forces_n(self, adc: np.ndarray, sensors: range) -> np.ndarray:
        """:meth:`station_force_n` of every row of counts (samples x sensors)."""
        r = resistance_from_adc(np.asarray(adc), self.r_m_ohm, self.adc_max)
        return np.sum([self.fits[i].force_n(r[:, i]) for i in sensors], axis=0)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "schema": CAL_SCHEMA,
            "r_m_ohm": self.r_m_ohm,
            "adc_max": self.adc_max,
            "loads_g": list(self.loads_g),
            "points": [pt.to_dict() for pt in self.points],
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
            points = tuple(
                CalPoint(float(pt["load_g"]), bool(pt["loading"]),
                         tuple(float(a) for a in pt["adc_counts"]),
                         float(pt["placed_s"]), float(pt["averaged_s"]))
                for pt in data.get("points", ())
            )  # fmt: skip
            cal = cls(
                int(data["r_m_ohm"]),
                int(data["adc_max"]),
                fits,
                tuple(float(g) for g in data.get("loads_g", ())),
                points,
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
    points: Sequence[tuple[float, bool, Sequence[float]]] | Sequence[CalPoint],
    r_m_ohm: int,
    adc_max: int,
    felt_n: np.ndarray | None = None,
) -> SensorCalibration:
    """Fit every sensor from (grams, loading, mean ADC per sensor) points, or from
    :class:`CalPoint` points (which the calibration keeps). ``felt_n`` (points x sensors) is
    the force each sensor felt, when it is known better than the loads (their creep,
    :func:`felt_loads_n`)."""
    if not points:
        raise CalibrationError("no calibration points")
    kept = tuple(pt for pt in points if isinstance(pt, CalPoint))
    rows = [(pt.grams, pt.loading, pt.adc) if isinstance(pt, CalPoint) else pt for pt in points]
    grams = np.array([pt[0] for pt in rows], dtype=float)
    loading = np.array([pt[1] for pt in rows], dtype=bool)
    adc = np.array([pt[2] for pt in rows], dtype=float)
    load_n = grams * 1e-3 * GRAVITY_M_S2
    fits = []
    for i in range(adc.shape[1]):
        r = resistance_from_adc(adc[:, i], r_m_ohm, adc_max)
        force = load_n if felt_n is None else np.where(load_n > 0, felt_n[:, i], 0.0)
        try:
            fits.append(fit_power_law(force, r, loading))
        except CalibrationError as exc:
            raise CalibrationError(f"sensor {i + 1}: {exc}") from exc
    loads = tuple(sorted(set(grams[grams > 0].tolist())))
    return SensorCalibration(r_m_ohm, adc_max, tuple(fits), loads, kept)


def felt_loads_n(points: Sequence[CalPoint], creep: Sequence[CreepFit]) -> np.ndarray:
    """The force every sensor felt at every point (points x sensors, N): its load plus the
    creep of the schedule's load history (``creep`` per sensor, :mod:`bench.creep`), from
    no creep at the first point (the opening 0 g)."""
    placed = np.array([pt.placed_s for pt in points])
    averaged = np.array([pt.averaged_s for pt in points])
    load_n = np.array([pt.grams for pt in points]) * 1e-3 * GRAVITY_M_S2
    # The load history as held values: each load from its placing, sampled again at its
    # window's mean time, where the low pass is read.
    t_s = np.ravel(np.column_stack([placed, averaged]))
    held = np.repeat(load_n, 2)
    felt = np.empty((len(points), len(creep)))
    for i, fit in enumerate(creep):
        felt[:, i] = load_n + creep_n(t_s, held, fit)[1::2]
    return felt


def creep_corrected(cal: SensorCalibration, creep: Sequence[CreepFit]) -> SensorCalibration:
    """``cal`` refitted on the forces its sensors felt (their creep, ``creep`` per sensor,
    taken into the loads): the laws then read the felt force, of which a sweep's own creep
    is taken out (:func:`bench.outputs.remove_creep`). :class:`CalibrationError` without the
    measured points (a calibration file from before they were kept)."""
    if not cal.points:
        raise CalibrationError("the sensor calibration has no measured points to correct")
    felt = felt_loads_n(cal.points, creep)
    return fit_calibration(cal.points, cal.r_m_ohm, cal.adc_max, felt)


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
    points: list[CalPoint] = []
    automatic = True
    try:
        for k, (grams, up) in enumerate(schedule):
            if automatic:
                automatic = client.load(grams)
            if not automatic:
                if prompt is None:
                    raise CalibrationError("the rig cannot place weights and nobody to ask")
                prompt(_instruction(grams, up))
            settle = client.collect(settle_s)
            window = client.collect(average_s)
            if not window:
                raise CalibrationError(f"no samples at {grams:g} g")
            mean = np.mean([ts.sample.adc for ts in window], axis=0)
            placed_ms = (settle or window)[0].sample.t_ms
            averaged_ms = np.mean([ts.sample.t_ms for ts in window])
            points.append(CalPoint(grams, up, tuple(mean.tolist()), placed_ms / 1000.0,
                                   float(averaged_ms) / 1000.0))  # fmt: skip
            if progress is not None:
                progress(k + 1, len(schedule), f"{grams:g} g {'up' if up else 'down'}")
    finally:
        if automatic and client.fault is None:
            client.load(None)
    return fit_calibration(points, info.r_m_ohm, info.adc_max)

"""Files made from a fit: the vehicle file's motor section, autopilot parameters, plots, JSON.

Shell around :mod:`bench.fit`: reads nothing but what it is given, writes into one output
directory and returns the paths it wrote.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.creep import CreepFit, creep_n
from bench.errors import CalibrationError
from bench.fit import MotorFit, StepMean, fit_motor, measured_k1
from bench.rig_model import PWM_GRID_US
from bench.sensor_cal import SensorCalibration, creep_corrected
from bench.sweep_rows import dwelt_runs, measure_creep, run_forces, step_means
from companion.vehicle import MotorCurve, Vehicle, load_vehicle, save_vehicle

FIT_SCHEMA = "bench-fit/1"


def remove_creep(
    rows: Iterable[Mapping[str, str]], cal: SensorCalibration, sensors_per_motor: int
) -> tuple[list[Mapping[str, str]], dict[int, CreepFit]]:
    """The rows with the sensors' creep taken out of ``force_n``, and the creep measured
    per motor (:func:`measure_creep`). The calibration ``cal`` the sweep used was made
    under creep too and holds part of it: it is refitted on the forces its sensors felt
    (:func:`bench.sensor_cal.creep_corrected`), every row's force recomputed from its
    counts, and then the creep of the run's own history subtracted. Without a dwell, or
    without the calibration's measured points, the rows are returned as they are."""
    rows = list(rows)
    creep = measure_creep(rows)
    if not creep or not cal.points:
        return rows, creep
    none = CreepFit(kappa=0.0, tau_s=1.0, residual_rms_n=0.0)
    per_sensor = [creep.get(i // sensors_per_motor + 1, none) for i in range(len(cal.fits))]
    felt_cal = creep_corrected(cal, per_sensor)
    adc_columns = [k for k in rows[0] if k.startswith("adc_")]
    by_motor: dict[int, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        by_motor[int(r["motor"])].append(i)
    for motor, index in by_motor.items():
        adc = np.array([[float(rows[i][k]) for k in adc_columns] for i in index])
        first = (motor - 1) * sensors_per_motor
        forces = felt_cal.station_forces_n(adc, range(first, first + sensors_per_motor))
        for i, f in zip(index, forces, strict=True):
            rows[i] = {**rows[i], "force_n": f"{f:.9g}"}
    for motor, index, phases in dwelt_runs(rows):
        t_s, force = run_forces(rows, index, phases)
        for i, c in zip(index, creep_n(t_s, force, creep[motor]), strict=True):
            rows[i] = {**rows[i], "force_n": f"{float(rows[i]['force_n']) - c:.9g}"}
    return rows, creep


def fit_rows(
    rows: list[dict[str, str]],
    vehicle: Vehicle,
    cal: SensorCalibration | None = None,
    sensors_per_motor: int = 0,
) -> tuple[dict[int, MotorFit], dict[int, list[StepMean]]]:
    """Fit every motor present in sweep-log rows; also return the step means. Where the
    sweep dwelt, the sensors' creep is measured; with the sweep's sensor calibration
    ``cal`` (and the rig's ``sensors_per_motor``) it is also taken out
    (:func:`remove_creep`)."""
    removed = cal is not None and bool(cal.points) and sensors_per_motor > 0
    if removed:
        rows, creep = remove_creep(rows, cal, sensors_per_motor)
    else:
        creep = measure_creep(rows)
    means = step_means(rows)
    if not means:
        raise CalibrationError("the sweep log has no complete averaging window")
    fits = {}
    for m, steps in sorted(means.items()):
        fit = replace(
            fit_motor(m, steps, vehicle.pwm_min_us, vehicle.pwm_max_us), creep=creep.get(m)
        )
        if fit.creep is not None and not removed:
            fit = replace(fit, warnings=(*fit.warnings, _creep_left(m, fit.creep)))
        fits[m] = fit
    return fits, means


def _creep_left(motor: int, creep: CreepFit) -> str:
    share = 100 * (creep.step_share or 0.0)
    return (
        f"motor {motor}: the sensors' creep was measured ({share:.2f} % of the steps) but not"
        " taken out: the sweep's sensor calibration, with its points, was not found"
    )


def motor_report(fit: MotorFit) -> dict:
    """JSON-ready summary of one motor's fit."""
    lo, hi = fit.usable_range_us
    grid = np.array(PWM_GRID_US, dtype=float)
    report = {
        "pwm_grid_us": list(PWM_GRID_US),
        "thrust_n_at_pwm": [float(v) for v in fit.thrust_n(grid)],
        "thrust_se_n_at_pwm": [float(v) for v in fit.thrust_se_n(grid)],
        "usable_range_pwm_us": [lo, hi],
        "measured_range_pwm_us": list(fit.pwm_range_us),
        "curved_model": "T linear between a level per step PWM (thrust_<PWM>_us_n); branch "
        "term d*(e0 + e1*s + e2*s^2), s = (PWM - 1500)/500, d = -1 rising, +1 falling",
        "curved_params": {k: v.to_dict() for k, v in fit.curved_params.items()},
        "curved_residuals": fit.curved_residuals.to_dict(),
        "linear_model": "T = intercept + slope*PWM over the usable range",
        "linear_intercept_n": fit.linear_intercept.to_dict(),
        "linear_slope_n_per_us": fit.linear_slope_n_per_us.to_dict(),
        "linear_residuals": fit.linear_residuals.to_dict(),
        "ardupilot": fit.ardupilot,
        "px4": {"THR_MDL_FAC": fit.px4_thr_mdl_fac, "THR_MDL_FAC_raw": fit.px4_thr_mdl_fac_raw},
        "warnings": list(fit.warnings),
    }
    if fit.k2_n_s2 is not None:
        report["k2_n_s2"] = fit.k2_n_s2.to_dict()
        report["k2_loglog_slope"] = fit.k2_loglog_slope.to_dict() if fit.k2_loglog_slope else None
        report["k2_intercept_flag"] = fit.k2_intercept_flag
    if fit.torque_ratio_m is not None:
        report["torque_ratio_m"] = fit.torque_ratio_m.to_dict()
    if fit.creep is not None:
        report["creep"] = fit.creep.to_dict()
    return report


def fitted_vehicle(base: Vehicle, fits: dict[int, MotorFit]) -> Vehicle:
    """The base vehicle with the fitted curves (and k2, k1 where rpm and torque were measured).

    Everything else (body, geometry, the other rotor entries) is the base's: the user's
    nominal. The rotor speed limits stay the base's too: thrust beyond a measured table's
    ends is clipped by the companion's command map, and its identifier takes the speeds the
    tables reach into account (an allocation held above the first step swept gave up yaw
    and tracked a 5-inch quad's eight 5x worse)."""
    curves = {m: MotorCurve(*f.curve_table()) for m, f in fits.items()}
    vehicle = base.with_motor_curves(curves)
    k2 = [f.k2_n_s2 for f in fits.values() if f.k2_n_s2 is not None]
    if len(k2) == len(fits) and k2:
        vehicle = replace(vehicle, k2_n_s2=float(np.mean([e.value for e in k2])))
        ratio = [f.torque_ratio_m for f in fits.values() if f.torque_ratio_m is not None]
        if len(ratio) == len(fits):
            k1, k1_std_pct = measured_k1(ratio, k2)
            vehicle = replace(vehicle, k1_n_m_s2=k1, k1_std_pct=k1_std_pct)
    return replace(vehicle, name=f"{base.name}-bench")


def _ap_params(fits: dict[int, MotorFit]) -> dict[str, float]:
    # ArduPilot has one set for all motors: the mean; per-motor values are in fit.json.
    keys = ("MOT_THST_EXPO", "MOT_SPIN_MIN", "MOT_SPIN_MAX")
    return {k: float(np.mean([f.ardupilot[k] for f in fits.values()])) for k in keys}


def _range_text(fits: dict[int, MotorFit]) -> str:
    lo = np.mean([f.usable_range_us[0] for f in fits.values()])
    hi = np.mean([f.usable_range_us[1] for f in fits.values()])
    return f"{lo:.0f}..{hi:.0f} us"


def write_outputs(
    fits: dict[int, MotorFit],
    base_vehicle_path: str | Path,
    out_dir: str | Path,
    plots: bool = True,
    extra: dict | None = None,
    means: dict[int, list[StepMean]] | None = None,
) -> tuple[dict, dict[str, str]]:
    """Write vehicle.toml, fit.json, ardupilot.parm, px4.params and plots; return
    (report, files)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = load_vehicle(base_vehicle_path)
    files: dict[str, str] = {}
    vehicle = fitted_vehicle(base, fits)
    vpath = out / "vehicle.toml"
    save_vehicle(vehicle, vpath)
    load_vehicle(vpath)
    files["vehicle"] = str(vpath)

    ap = _ap_params(fits)
    ap_path = out / "ardupilot.parm"
    ap_path.write_text(
        "# thrust linearisation from the motor bench (mean over motors)\n"
        + "".join(f"{k},{v:.4f}\n" for k, v in ap.items()),
        encoding="utf-8",
    )
    files["ardupilot"] = str(ap_path)
    fac = float(np.mean([f.px4_thr_mdl_fac for f in fits.values()]))
    px4_path = out / "px4.params"
    px4_path.write_text(
        "# Onboard parameters for Vehicle 1 (motor bench)\n"
        f"# with PWM_MAIN_MIN/MAX at the usable range, {_range_text(fits)}\n"
        "# Vehicle-Id Component-Id Name Value Type\n"
        f"1\t1\tTHR_MDL_FAC\t{fac:.4f}\t9\n",
        encoding="utf-8",
    )
    files["px4"] = str(px4_path)

    if plots:
        for m, f in fits.items():
            path = plot_motor(f, out / f"motor_{m}.png", (means or {}).get(m))
            if path is not None:
                files[f"plot_motor_{m}"] = str(path)

    report = {
        "schema": FIT_SCHEMA,
        "pwm_grid_us": list(PWM_GRID_US),
        "motors": {str(m): motor_report(f) for m, f in fits.items()},
        "ardupilot": ap,
        "px4": {"THR_MDL_FAC": fac},
        "vehicle": {
            "k2_n_s2": vehicle.k2_n_s2,
            "k1_n_m_s2": vehicle.k1_n_m_s2,
            "k1_std_pct": vehicle.k1_std_pct,
        },
        **(extra or {}),
    }
    fit_path = out / "fit.json"
    files["fit"] = str(fit_path)
    report["files"] = dict(files)
    fit_path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report, files


def plot_motor(fit: MotorFit, path: Path, steps: list[StepMean] | None = None) -> Path | None:
    """Thrust vs PWM with the fitted models; None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    lo, hi = fit.usable_range_us
    p0, p1 = fit.pwm_range_us
    grid = np.linspace(p0, p1, 200)
    fig, ax = plt.subplots(figsize=(6, 4))
    t = fit.thrust_n(grid)
    se = fit.thrust_se_n(grid)
    ax.fill_between(grid, t - 1.96 * se, t + 1.96 * se, alpha=0.3, label="95 % band")
    ax.plot(grid, t, label="curved model")
    line = fit.linear_intercept.value + fit.linear_slope_n_per_us.value * grid
    ax.plot(grid, line, "--", label="linear (usable range)")
    ax.axvspan(lo, hi, color="0.9", zorder=0, label="usable range")
    for direction, marker, label in ((-1, "^", "rising steps"), (1, "v", "falling steps")):
        pts = [s for s in steps or () if s.direction == direction]
        if pts:
            ax.plot([s.pwm_us for s in pts], [s.thrust_n for s in pts], marker, label=label)
    ax.set_xlabel("PWM (us)")
    ax.set_ylabel("thrust (N)")
    ax.set_title(f"motor {fit.motor}")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

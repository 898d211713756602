"""``bench fit``: thrust curves from a sweep log; writes the vehicle file and autopilot params."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bench import _options
from bench.outputs import fit_rows, write_outputs
from bench.sensor_cal import SensorCalibration, load_calibration
from bench.sweep import manifest_path, read_log, read_manifest
from companion.vehicle import default_nominal_path, load_vehicle

DEPRECATED = {"--base-vehicle": "--nominal"}

DESCRIPTION = (
    "Fit each motor's thrust against PWM (a line over the usable range and a curved model "
    "with the high-speed fall-off, 95 % intervals, residual checks, k2 and the yaw torque "
    "ratio where measured); write vehicle.toml (the base vehicle with the fitted motor "
    "section), ardupilot.parm, px4.params, fit.json and a plot per motor."
)


def add_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared with calibrate."""
    parser.add_argument(
        "--nominal",
        type=Path,
        default=None,
        metavar="FILE",
        help="nominal vehicle file whose motor section is replaced (default: the shipped "
        "paper_nominal)",
    )
    parser.add_argument(
        "--out-dir",
        type=Path,
        default=Path("bench-out"),
        metavar="DIR",
        help="folder for vehicle.toml, the parameter files, fit.json and the plots",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bench fit``."""
    parser.add_argument(
        "--csv", type=Path, default=Path("sweep.csv"), metavar="FILE", help="sweep log to fit"
    )
    add_fit_arguments(parser)


def text_summary(report: dict) -> str:
    """Human-readable table of a fit report."""
    lines = ["motor  usable range (us)   T(1500) N  +-se %   T(2000) N   expo    k2 (N s^2)"]
    for m, r in report["motors"].items():
        lo, hi = r["usable_range_pwm_us"]
        t = dict(zip(r["pwm_grid_us"], r["thrust_n_at_pwm"], strict=True))
        se = dict(zip(r["pwm_grid_us"], r["thrust_se_n_at_pwm"], strict=True))
        k2 = r.get("k2_n_s2", {}).get("value")
        k2_text = f"{k2:.3e}" if k2 else "-"
        lines.append(
            f"{m:>5}  {lo:6.0f} .. {hi:6.0f}   {t[1500]:9.3f}  {100 * se[1500] / t[1500]:6.3f}   "
            f"{t[2000]:9.3f}   {r['ardupilot']['MOT_THST_EXPO']:+.2f}   {k2_text}"
        )
        lines += [f"       warning: {w}" for w in r["warnings"]]
    vehicle = report.get("vehicle", {})
    if vehicle.get("k1_std_pct") is not None:
        lines.append(
            f"k1 {vehicle['k1_n_m_s2']:.4e} N m s^2 +- {vehicle['k1_std_pct']:.3f} % "
            "(yaw torque ratio times k2; the identifier's prior on its error)"
        )
    return "\n".join(lines)


def _sweep_calibration(csv_path: Path) -> tuple[SensorCalibration | None, int]:
    """The sensor calibration a sweep log's manifest names, and the rig's sensors per
    motor (None, 0 without a manifest or that file: the creep is then only measured)."""
    if not manifest_path(Path(csv_path)).exists():
        return None, 0
    manifest = read_manifest(Path(csv_path))
    cal_path = manifest.get("sensor_cal")
    if not cal_path or not Path(cal_path).exists():
        return None, 0
    return load_calibration(cal_path), int(manifest["board"]["sensors_per_motor"])


def fit_and_write(args: argparse.Namespace, extra: dict | None = None) -> dict:
    """Fit the log in ``args.csv`` and write every output; return the report."""
    base = args.nominal or default_nominal_path()
    nominal = load_vehicle(base)
    cal, sensors_per_motor = _sweep_calibration(args.csv)
    fits, means = fit_rows(read_log(args.csv), nominal, cal, sensors_per_motor)
    report, _ = write_outputs(
        fits, base, args.out_dir, plots=not args.no_plots, extra=extra, means=means
    )
    if not args.no_plots and fits and not any(k.startswith("plot_") for k in report["files"]):
        # plot_motor writes nothing without matplotlib: say so once, not per motor
        print(
            "bench: no plots: matplotlib is not installed; pip install 'asymquad[plots]'",
            file=sys.stderr,
        )
    return report


def run(args: argparse.Namespace) -> int:
    """Fit and write."""

    def body() -> int:
        report = fit_and_write(args, {"sweep_csv": str(args.csv)})
        print(text_summary(report), file=sys.stderr)
        if args.json:
            print(json.dumps(report))
        else:
            for name, path in report["files"].items():
                print(f"{name}: {path}")
        return 0

    return _options.guarded(body)

"""``bench calibrate``: sensor calibration, a sweep of every motor, the fit and its files."""

from __future__ import annotations

import argparse
import json
import sys

from bench import _options
from bench.arming import confirm_arming
from bench.fit_cli import add_fit_arguments, fit_and_write, text_summary
from bench.sensor_cal import load_calibration
from bench.sensor_cal_cli import add_cal_arguments, calibrate_sensors, quiet, summary
from bench.sweep import check_log, manifest_path, read_manifest, run_sweep
from companion.progress import Progress

DEPRECATED = {"--base-vehicle": "--nominal"}

DESCRIPTION = (
    "The whole flow on one port: calibrate the force sensors, sweep every motor up and "
    "down, fit, and write the vehicle file, the autopilot parameters, the plots and the logs."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bench calibrate``."""
    _options.add_port(parser)
    _options.add_limits(parser)
    _options.add_sweep(parser)
    add_cal_arguments(parser)
    add_fit_arguments(parser)
    parser.add_argument(
        "--sensor-cal",
        default=None,
        metavar="FILE",
        help="reuse this sensor calibration JSON instead of making one",
    )
    parser.add_argument("--resume", action="store_true", help="continue a cut sweep in --out-dir")


def run(args: argparse.Namespace) -> int:
    """Calibrate everything."""

    def body() -> int:
        settings = _options.sweep_settings(args)
        args.out_dir.mkdir(parents=True, exist_ok=True)
        args.out = args.out_dir / "sensor_cal.json"
        args.csv = args.out_dir / "sweep.csv"
        if args.resume and manifest_path(args.csv).exists():
            # every file to continue checked before the rig is opened
            read_manifest(args.csv)
            check_log(args.csv)
        with _options.open_client(args) as client:
            if args.sensor_cal:
                cal = load_calibration(args.sensor_cal)
                args.out = args.sensor_cal
            elif args.resume and args.out.exists():
                cal = load_calibration(args.out)
            else:
                cal = calibrate_sensors(client, args, args.out)
                print(summary(cal), file=sys.stderr)
            confirm_arming(args.yes)
            with Progress("bench sweep", unit="step", enabled=not quiet(args)) as bar:
                run_sweep(
                    client,
                    cal,
                    settings,
                    args.csv,
                    resume=args.resume,
                    progress=bar.callback(),
                    sensor_cal_path=str(args.out),
                )
        report = fit_and_write(args, {"sweep_csv": str(args.csv), "sensor_cal": str(args.out)})
        report["files"]["sensor_cal"] = str(args.out)
        report["files"]["sweep_csv"] = str(args.csv)
        print(text_summary(report), file=sys.stderr)
        if args.json:
            out = {
                "pwm_grid_us": report["pwm_grid_us"],
                "motors": {
                    m: {
                        "thrust_n_at_pwm": r["thrust_n_at_pwm"],
                        "thrust_se_n_at_pwm": r["thrust_se_n_at_pwm"],
                        "usable_range_pwm_us": r["usable_range_pwm_us"],
                        "k2_n_s2": r.get("k2_n_s2", {}).get("value"),
                        "torque_ratio_m": r.get("torque_ratio_m", {}).get("value"),
                        "ardupilot": r["ardupilot"],
                        "px4": r["px4"],
                        "warnings": r["warnings"],
                    }
                    for m, r in report["motors"].items()
                },
                "ardupilot": report["ardupilot"],
                "px4": report["px4"],
                "files": report["files"],
            }
            print(json.dumps(out))
        else:
            for name, path in report["files"].items():
                print(f"{name}: {path}")
        return 0

    return _options.guarded(body)

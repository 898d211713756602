"""``bench sweep``: every motor stepped up and back down, every sample logged to CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench import _options
from bench.arming import confirm_arming
from bench.sensor_cal import load_calibration
from bench.sweep import check_log_path, run_sweep
from companion.progress import Progress

DESCRIPTION = (
    "Sweep each motor's PWM up and back down in steps (settle, then average), logging one "
    "CSV row per sample with units in the header; --resume continues a cut sweep."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bench sweep``."""
    _options.add_port(parser)
    _options.add_limits(parser)
    _options.add_sweep(parser)
    parser.add_argument(
        "--sensor-cal",
        type=Path,
        required=True,
        metavar="FILE",
        help="sensor calibration JSON from bench sensor-cal",
    )
    parser.add_argument(
        "--csv", type=Path, default=Path("sweep.csv"), metavar="FILE", help="sample log to write"
    )
    parser.add_argument("--resume", action="store_true", help="continue the sweep in --csv")


def run(args: argparse.Namespace) -> int:
    """Sweep."""

    def body() -> int:
        settings = _options.sweep_settings(args)
        cal = load_calibration(args.sensor_cal)
        check_log_path(args.csv, args.resume)
        with _options.open_client(args) as client:
            confirm_arming(args.yes)
            with Progress("bench sweep", unit="step", enabled=not args.quiet) as bar:
                run_sweep(
                    client,
                    cal,
                    settings,
                    args.csv,
                    resume=args.resume,
                    progress=bar.callback(),
                    sensor_cal_path=str(args.sensor_cal),
                )
        print(f"sweep written to {args.csv}")
        return 0

    return _options.guarded(body)

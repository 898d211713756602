"""``bench sensor-cal``: known loads up and down, a power law per force sensor, saved as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bench import _options
from bench.client import BenchClient
from bench.errors import BenchError
from bench.sensor_cal import (
    DEFAULT_AVERAGE_S,
    DEFAULT_LOADS_G,
    DEFAULT_SETTLE_S,
    SensorCalibration,
    run_sensor_cal,
    save_calibration,
)
from companion.progress import Progress

DEPRECATED = {"--out": "--sensor-cal"}

DESCRIPTION = (
    "Calibrate the rig's FSR-402 sensors: known loads (placed by the rig, or by you when "
    "asked), rising then falling; fits log F against log R per sensor for the rig's "
    "measurement resistor and reports the residual and the hysteresis."
)


def parse_loads(text: str) -> tuple[float, ...]:
    """``50,100,200`` -> grams."""
    try:
        return tuple(float(g) for g in text.split(","))
    except ValueError as exc:
        raise BenchError(f"--loads-g: expected grams like 50,100,200, got {text!r}") from exc


def add_cal_arguments(parser: argparse.ArgumentParser) -> None:
    """Known loads and windows (shared with calibrate)."""
    parser.add_argument(
        "--loads-g",
        default=",".join(f"{g:g}" for g in DEFAULT_LOADS_G),
        help="calibration masses per sensor, grams",
    )
    parser.add_argument(
        "--cal-settle", type=float, default=DEFAULT_SETTLE_S, metavar="S", help="settle per load, s"
    )
    parser.add_argument(
        "--cal-average",
        type=float,
        default=DEFAULT_AVERAGE_S,
        metavar="S",
        help="averaging per load, s",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bench sensor-cal``."""
    _options.add_port(parser)
    add_cal_arguments(parser)
    parser.add_argument(
        "--sensor-cal",
        type=Path,
        default=Path("sensor_cal.json"),
        metavar="FILE",
        help="sensor calibration JSON to write",
    )
    parser.add_argument("--json", action="store_true", help="print the calibration as JSON")


def quiet(args: argparse.Namespace) -> bool:
    """No progress bar: ``--quiet`` or ``--json`` (both commands that calibrate have them)."""
    return bool(args.quiet or args.json)


def prompt_user(text: str) -> None:
    """Ask on stderr, wait for Enter on stdin."""
    print(f"bench: {text}", file=sys.stderr, flush=True)
    if not sys.stdin.readline():
        raise BenchError("stdin closed while waiting for the weights")


def summary(cal: SensorCalibration) -> str:
    """A table of the fits."""
    lines = ["sensor  exponent b  residual rms  hysteresis"]
    for i, f in enumerate(cal.fits):
        lines.append(
            f"{i + 1:>6}  {f.b:10.3f}  {100 * f.residual_rms_rel:10.2f} %  "
            f"{100 * f.hysteresis_rel:8.1f} %"
        )
    return "\n".join(lines)


def calibrate_sensors(
    client: BenchClient, args: argparse.Namespace, path: Path
) -> SensorCalibration:
    """Run the calibration on an open client and save it to ``path``."""
    with Progress("bench sensor-cal", unit="load", enabled=not quiet(args)) as bar:
        cal = run_sensor_cal(
            client,
            parse_loads(args.loads_g),
            args.cal_settle,
            args.cal_average,
            prompt=prompt_user,
            progress=bar.callback(),
        )
    save_calibration(cal, path)
    return cal


def run(args: argparse.Namespace) -> int:
    """Calibrate and save."""

    def body() -> int:
        with _options.open_client(args, with_limits=False) as client:
            cal = calibrate_sensors(client, args, args.sensor_cal)
        print(summary(cal), file=sys.stderr)
        if args.json:
            print(json.dumps({**cal.to_dict(), "file": str(args.sensor_cal)}))
        else:
            print(f"sensor calibration written to {args.sensor_cal}")
        return 0

    return _options.guarded(body)

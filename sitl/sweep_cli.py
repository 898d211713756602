"""``sitl sweep``: closed-loop flights over a grid of parameter errors, controllers and seeds."""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from companion import arguments
from companion.errors import CompanionError
from companion.progress import Progress
from companion.vehicle import PARAM_ERROR_TARGETS, load_vehicle
from sitl.errors import SitlError
from sitl.harness import STARTS, FlightConfig
from sitl.sweep import (
    CONTROLLERS,
    DEFAULT_ERRORS,
    SweepSpec,
    run_sweep,
)

DESCRIPTION = (
    "Fly a grid of initial parameter errors x controllers x adaptive/fixed x wind x seeds "
    "on a local process pool (--workers) or a Dask cluster (--scheduler tcp://HOST:PORT). "
    "Rows are appended to a JSON-lines file as they finish; --resume skips finished points."
)
ONE_AT_A_TIME = ("mass", "Ix", "Iy", "Iz", "products")
DEPRECATED = {
    "--errors": "--param-errors",
    "--targets": "--param-error-targets",
    "--vehicle": "--truth",
    "--no-progress": "--quiet",
}


MAX_LIST_LENGTH = 10_000
"""More errors or seeds than this in one sweep is a typo, not a plan (and would not fit)."""


def _floats(text: str) -> tuple[float, ...]:
    """'a,b,c' or 'start:stop:step' (stop included) as relative errors, each > -1 and <= 10."""
    try:
        if ":" in text:
            start, stop, step = (arguments.param_error(x) for x in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError("step must be > 0 and stop >= start")
            count = round((stop - start) / step) + 1
            if count > MAX_LIST_LENGTH:
                raise ValueError(f"{count} values, at most {MAX_LIST_LENGTH}")
            return tuple(round(start + i * step, 6) for i in range(count))
        values = tuple(arguments.param_error(x) for x in text.split(",") if x.strip())
        if not values or len(values) > MAX_LIST_LENGTH:
            raise ValueError(f"1 to {MAX_LIST_LENGTH} values")
        return values
    except (ValueError, argparse.ArgumentTypeError) as exc:
        raise argparse.ArgumentTypeError(f"bad error list {text!r}: {exc}") from exc


def _names(choices: tuple[str, ...]):
    def parse(text: str) -> tuple[str, ...]:
        names = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [n for n in names if n not in choices]
        if bad or not names:
            raise argparse.ArgumentTypeError(f"choose from {', '.join(choices)}; got {text!r}")
        return names

    return parse


def _seeds(text: str) -> tuple[int, ...]:
    """A count N (seeds 0..N-1, 1 <= N <= MAX_LIST_LENGTH) or a comma list of seeds."""
    try:
        if "," in text:
            seeds = tuple(arguments.seed(x) for x in text.split(","))
        else:
            seeds = tuple(range(arguments.integer(at_least=1, at_most=MAX_LIST_LENGTH)(text)))
        if len(seeds) > MAX_LIST_LENGTH:
            raise ValueError(f"at most {MAX_LIST_LENGTH} seeds")
        return seeds
    except (ValueError, argparse.ArgumentTypeError) as exc:
        raise argparse.ArgumentTypeError(f"bad seeds {text!r}: {exc}") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sitl sweep``."""
    default_errors = ",".join(f"{e:g}" for e in DEFAULT_ERRORS)
    parser.add_argument(
        "--param-errors",
        type=_floats,
        default=DEFAULT_ERRORS,
        metavar="LIST",
        help="relative errors of the belief's parameters, 'a,b,c' or 'start:stop:step' "
        f"(default {default_errors})",
    )
    parser.add_argument(
        "--one-at-a-time",
        action="store_true",
        help="also apply the error to each parameter alone: " + ", ".join(ONE_AT_A_TIME),
    )
    parser.add_argument(
        "--param-error-targets",
        type=_names(PARAM_ERROR_TARGETS),
        default=None,
        metavar="LIST",
        help="which parameters the error applies to, comma separated "
        f"({', '.join(PARAM_ERROR_TARGETS)}; default all = mass and inertia together)",
    )
    parser.add_argument(
        "--controllers",
        type=_names(CONTROLLERS),
        default=CONTROLLERS,
        metavar="LIST",
        help=f"controllers, comma separated (default {','.join(CONTROLLERS)})",
    )
    parser.add_argument(
        "--adaptive",
        choices=("both", "on", "off"),
        default="both",
        help="fly adaptive (on), fixed (off) or each point both ways",
    )
    parser.add_argument(
        "--turbulence",
        type=_names(("none", "light", "moderate", "severe")),
        default=("none",),
        metavar="LIST",
        help="turbulence levels, comma separated (none, light, moderate, severe; default none)",
    )
    parser.add_argument(
        "--wind-speed",
        type=arguments.non_negative,
        default=0.0,
        metavar="M_S",
        help="mean wind speed, m/s",
    )
    parser.add_argument(
        "--seeds",
        type=_seeds,
        default=(0, 1, 2),
        metavar="N|LIST",
        help="a count N (seeds 0..N-1) or a comma list (default 3: seeds 0,1,2)",
    )
    parser.add_argument(
        "--duration", type=arguments.duration, default=30.0, metavar="S", help="flight length, s"
    )
    parser.add_argument(
        "--output",
        choices=("motors", "attitude"),
        default="motors",
        help="control path of the flights: motors (per-motor) or attitude (attitude and thrust)",
    )
    parser.add_argument(
        "--start",
        choices=STARTS,
        default="hover",
        help="hover: airborne on the wrong belief; takeoff: from the ground as companion fly "
        "(the paper's claims are checked on takeoff: docs/sweeps.md)",
    )
    parser.add_argument(
        "--truth",
        type=Path,
        default=None,
        metavar="FILE",
        help="truth vehicle file the plant flies (default: the shipped paper_truth)",
    )
    parser.add_argument(
        "--nominal",
        type=Path,
        default=None,
        metavar="FILE",
        help="nominal vehicle file, the controllers' belief (default: the shipped paper_nominal)",
    )
    parser.add_argument(
        "--results",
        type=Path,
        default=Path("sweep.jsonl"),
        metavar="FILE",
        help="JSON-lines results file written row by row",
    )
    parser.add_argument("--resume", action="store_true", help="skip points already in --results")
    parser.add_argument(
        "--workers",
        type=arguments.workers,
        default=os.cpu_count() or 1,
        metavar="N",
        help="local worker processes (default: one per core)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask distributed scheduler address, e.g. tcp://127.0.0.1:8786",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object at the end (no progress bar)"
    )


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    """The grid the options describe."""
    base = replace(
        FlightConfig(),
        duration_s=args.duration,
        output=args.output,
        start=args.start,
        wind_speed_m_s=args.wind_speed,
        truth_path=str(args.truth) if args.truth else None,
        nominal_path=str(args.nominal) if args.nominal else None,
    )
    targets = args.param_error_targets or ("all",)
    if args.one_at_a_time:
        targets = tuple(dict.fromkeys((*targets, *ONE_AT_A_TIME)))
    adaptive = {"both": (True, False), "on": (True,), "off": (False,)}[args.adaptive]
    return SweepSpec(
        errors=args.param_errors,
        targets=targets,
        controllers=args.controllers,
        adaptive=adaptive,
        turbulence=args.turbulence,
        seeds=args.seeds,
        base=base,
    )


def check_vehicle_files(args: argparse.Namespace) -> None:
    """Load the truth and nominal files once here, so a bad one is one line now rather than
    an error in every worker (VehicleFileError)."""
    for path in (args.truth, args.nominal):
        if path is not None:
            load_vehicle(path)


def run(args: argparse.Namespace) -> int:
    """Run ``sitl sweep``."""
    try:
        check_vehicle_files(args)
        spec = spec_from_args(args)
        with Progress("sitl sweep", unit="flight", enabled=not (args.quiet or args.json)) as bar:
            outcome = run_sweep(
                spec,
                args.results,
                workers=max(1, args.workers),
                scheduler=args.scheduler,
                resume=args.resume,
                progress=bar,
            )
    except (SitlError, CompanionError) as exc:
        print(f"sitl sweep: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"sitl sweep: interrupted; finished points are in {args.results}, "
            "run again with --resume",
            file=sys.stderr,
        )
        return 130
    summary = {
        "points": outcome.points,
        "flown": outcome.flown,
        "skipped": outcome.skipped,
        "vehicle_s": outcome.vehicle_s,
        "wall_s": outcome.wall_s,
        "vehicle_s_per_wall_s": outcome.vehicle_s / outcome.wall_s if outcome.wall_s else 0.0,
        "output": outcome.output,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"sitl sweep: {outcome.flown} flown, {outcome.skipped} already done, "
            f"{outcome.vehicle_s:.0f} vehicle-s in {outcome.wall_s:.1f} s wall "
            f"({summary['vehicle_s_per_wall_s']:.1f} vehicle-s/s) -> {outcome.output}"
        )
    return 0

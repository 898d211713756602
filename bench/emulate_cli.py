"""``bench emulate``: a virtual rig on a pseudo-terminal, served until SIGINT or SIGTERM."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path

from bench._options import EXIT_ERROR, EXIT_USAGE
from bench.rig import FAULT_KINDS, RigError, RigOptions, VirtualRig
from bench.rig_model import PWM_GRID_US
from companion.vehicle import VehicleFileError, default_truth_path, load_vehicle

DEPRECATED = {"--vehicle": "--truth"}

DESCRIPTION = (
    "Serve a virtual thrust rig (motors from a vehicle file's truth, FSR-402 sensors, the "
    "board's watchdog and injectable faults) on a pseudo-terminal, and print its path."
)


def _fault(text: str) -> tuple[str, float]:
    kind, _, after = text.partition("@")
    if kind not in FAULT_KINDS:
        raise argparse.ArgumentTypeError(f"fault {kind!r}: choose from {', '.join(FAULT_KINDS)}")
    try:
        return kind, float(after or 0.0)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"fault time {after!r} is not a number") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bench emulate``."""
    parser.add_argument(
        "--truth",
        type=Path,
        default=None,
        metavar="FILE",
        help="truth vehicle file the rig's motors follow (default: the shipped paper_truth)",
    )
    parser.add_argument("--seed", type=int, default=1, help="seed of the rig's spreads and noise")
    parser.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="physics seconds per wall second (e.g. 10 for quick tests; default 1)",
    )
    parser.add_argument(
        "--fault",
        type=_fault,
        action="append",
        default=[],
        metavar="KIND@SECONDS",
        help=f"inject a fault this long after the first ARM ({', '.join(FAULT_KINDS)})",
    )
    parser.add_argument("--late-s", type=float, default=1.0, help="length of a 'late' gap, s")
    parser.add_argument("--events", type=Path, default=None, help="append rig events (JSON lines)")
    parser.add_argument(
        "--fields", default="RVIT", help="optional channels: R rpm, V volts, I amps, T torque"
    )
    parser.add_argument(
        "--manual-loads", action="store_true", help="no load changer (LOAD gets UNSUPPORTED)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON line when ready")


def run(args: argparse.Namespace) -> int:
    """Serve until stopped."""
    if any(c not in "RVIT" for c in args.fields):
        print(f"bench emulate: --fields {args.fields!r}: letters from RVIT", file=sys.stderr)
        return EXIT_USAGE
    try:
        vehicle = load_vehicle(args.truth or default_truth_path())
        rig = VirtualRig(
            vehicle,
            RigOptions(
                seed=args.seed,
                time_scale=args.time_scale,
                faults=list(args.fault),
                late_s=args.late_s,
                events_path=args.events,
                fields=args.fields,
                supports_load=not args.manual_loads,
            ),
        )
    except (VehicleFileError, RigError) as exc:
        print(f"bench emulate: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()
        rig.request_stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    truth = rig.truth
    if args.json:
        info = {
            "port": rig.port,
            "pid": os.getpid(),
            "pwm_grid_us": list(PWM_GRID_US),
            "truth_thrust_n": truth.truth_grid_n(),
            "truth_k2_n_s2": {str(i + 1): float(v) for i, v in enumerate(truth.k2_n_s2)},
            "truth_torque_ratio_m": {
                str(i + 1): float(v) for i, v in enumerate(truth.torque_ratio_m)
            },
            "r_m_ohm": truth.r_m_ohm,
            "seed": args.seed,
            "time_scale": args.time_scale,
        }
        print(json.dumps(info), flush=True)
    else:
        print(rig.port, flush=True)
        print(
            f"bench emulate: virtual rig on {rig.port} (Ctrl-C to stop); "
            f"try: bench calibrate --port {rig.port}",
            file=sys.stderr,
            flush=True,
        )
    try:
        rig.serve()
    finally:
        rig.stop()
    if not stop.is_set():
        print("bench emulate: the port was unplugged (fault); stopping", file=sys.stderr)
    return 0

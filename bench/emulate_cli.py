"""``bench emulate``: a virtual rig on a pseudo-terminal, served until SIGINT or SIGTERM.

``--firmware`` serves the rig's real firmware instead: the sketch, built with Debian's AVR
toolchain, on a simulated board (:mod:`bench.hil.rig`), with the same physics. It has no
load changer, so known loads are placed by ``load <grams>`` / ``load off`` lines on stdin.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path

from bench._options import EXIT_ERROR, EXIT_USAGE
from bench.errors import BenchError
from bench.hil.build import BOARDS, DEFAULT_BOARD
from bench.hil.hands import HandsCommandError, command_for, parse_command
from bench.hil.rig import FirmwareRig, FirmwareRigOptions
from bench.rig import FAULT_KINDS, RigOptions, VirtualRig
from bench.rig_model import PWM_GRID_US, RigTruth
from companion import arguments
from companion.errors import CompanionError
from companion.vehicle import default_truth_path, load_vehicle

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
    parser.add_argument(
        "--seed", type=arguments.seed, default=1, help="seed of the rig's spreads and noise"
    )
    parser.add_argument(
        "--time-scale",
        type=arguments.time_scale,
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
    parser.add_argument(
        "--late-s", type=arguments.positive, default=1.0, help="length of a 'late' gap, s"
    )
    parser.add_argument("--events", type=Path, default=None, help="append rig events (JSON lines)")
    parser.add_argument(
        "--fields",
        default=None,
        help="optional channels: R rpm, V volts, I amps, T torque (default RVIT)",
    )
    parser.add_argument(
        "--manual-loads", action="store_true", help="no load changer (LOAD gets UNSUPPORTED)"
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="the board's clock runs only as the host steps it (bench calibrate --window-clock"
        " step): the same --seed gives the same calibration however busy the computer",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON line when ready")
    parser.add_argument(
        "--firmware",
        action="store_true",
        help="run bench/firmware/thrust_rig.ino on a simulated board (simavr) instead of the"
        " Python rig; place loads with 'load <grams>' / 'load off' on stdin",
    )
    parser.add_argument(
        "--board", choices=sorted(BOARDS), default=DEFAULT_BOARD, help="with --firmware: board"
    )
    parser.add_argument(
        "--build-dir",
        type=Path,
        default=None,
        help="with --firmware: where the ELF and the simulator are built (default: a cache)",
    )


def _truth_info(truth: RigTruth, args: argparse.Namespace, port: str) -> dict:
    return {
        "port": port,
        "pid": os.getpid(),
        "pwm_grid_us": list(PWM_GRID_US),
        "truth_thrust_n": truth.truth_grid_n(),
        "truth_k2_n_s2": {str(i + 1): float(v) for i, v in enumerate(truth.k2_n_s2)},
        "truth_torque_ratio_m": {str(i + 1): float(v) for i, v in enumerate(truth.torque_ratio_m)},
        "r_m_ohm": truth.r_m_ohm,
        "seed": args.seed,
        "time_scale": args.time_scale,
        "lockstep": args.lockstep,
    }


def run(args: argparse.Namespace) -> int:
    """Serve until stopped."""
    if args.firmware:
        return _run_firmware(args)
    fields = "RVIT" if args.fields is None else args.fields
    if any(c not in "RVIT" for c in fields):
        print(f"bench emulate: --fields {fields!r}: letters from RVIT", file=sys.stderr)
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
                fields=fields,
                supports_load=not args.manual_loads,
                lockstep=args.lockstep,
            ),
        )
    except (BenchError, CompanionError) as exc:
        print(f"bench emulate: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    stop = _stop_on_signals(rig)
    if args.json:
        print(json.dumps(_truth_info(rig.truth, args, rig.port)), flush=True)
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


def _run_firmware(args: argparse.Namespace) -> int:
    """Serve the firmware on a simulated board until stopped (or until it ends)."""
    refused = [
        name
        for name, given in (
            ("--fault", args.fault),
            ("--fields", args.fields is not None),
            ("--lockstep", args.lockstep),
        )
        if given
    ]
    if refused:
        print(
            f"bench emulate: {' and '.join(refused)}: the Python rig's, not --firmware's"
            " (the sketch measures no optional channel, takes no injected fault and keeps"
            " its own time)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        vehicle = load_vehicle(args.truth or default_truth_path())
        rig = FirmwareRig(
            vehicle,
            FirmwareRigOptions(
                seed=args.seed,
                time_scale=args.time_scale,
                events_path=args.events,
                board=args.board,
                build_dir=args.build_dir,
            ),
        )
    except (BenchError, CompanionError) as exc:
        print(f"bench emulate: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    stop = _stop_on_signals(rig)
    out_lock = threading.Lock()
    if args.json:
        info = {**_truth_info(rig.truth, args, rig.port), "board": args.board, "elf": str(rig.elf)}
        print(json.dumps(info), flush=True)
    else:
        print(rig.port, flush=True)
        print(
            f"bench emulate: firmware {rig.elf.name} on a simulated {args.board} at {rig.port}"
            f" (Ctrl-C to stop); try: bench calibrate --port {rig.port}, and place its"
            " weights here with: load <grams> / load off",
            file=sys.stderr,
            flush=True,
        )
    threading.Thread(
        target=_place_loads_from_stdin, args=(rig, args.json, out_lock), daemon=True
    ).start()
    try:
        rig.serve()
    finally:
        rig.stop()
    if not stop.is_set():
        print(f"bench emulate: the simulator ended: {rig.harness_error()}", file=sys.stderr)
        return EXIT_ERROR
    return 0


def _place_loads_from_stdin(rig: FirmwareRig, as_json: bool, out_lock: threading.Lock) -> None:
    """The hands: ``load <grams>`` / ``load off`` lines on stdin place the weights."""
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            grams = parse_command(line)
        except HandsCommandError as exc:
            print(f"bench emulate: {exc}", file=sys.stderr, flush=True)
            continue
        rig.place_weights(grams)
        with out_lock:
            if as_json:
                print(json.dumps({"load_g": grams}), flush=True)
            else:
                print(f"bench emulate: {command_for(grams)} placed", file=sys.stderr, flush=True)


def _stop_on_signals(rig: VirtualRig | FirmwareRig) -> threading.Event:
    """SIGTERM and SIGINT stop ``rig``; the event returned is set when one came."""
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()
        rig.request_stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return stop

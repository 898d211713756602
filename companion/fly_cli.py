"""``companion fly``: fly the figure-eight on a vehicle over MAVLink.

Progress and failsafes go to stderr; the result (a summary, or with ``--json`` one JSON
object) to stdout. The exit code is 0 for a flight that landed and disarmed, 3 when it was
aborted (a refused command, lost link, stale telemetry), 4 when it landed after a failsafe
took over, 5 when the vehicle stopped obeying (disarmed, grounded or flying someone else's
setpoints) or reported implausible telemetry, 130 after an interrupt (it lands and disarms
first), 1 for a bad vehicle file, key or connection, 2 for bad options.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion.errors import CompanionError

os.environ.setdefault("MAVLINK20", "1")

from companion import arguments
from companion.controllers import CONTROLLER_NAMES
from companion.rate_params_cli import apply_rate_params, inertia_not_identified, write_rate_params

DESCRIPTION = (
    "Fly the paper's figure-eight with an (adaptive) controller over MAVLink: heartbeat, "
    "message intervals, setpoint streaming, OFFBOARD (PX4) or GUIDED (ArduCopter), arm, "
    "take-off, trajectory, landing, disarm, with failsafes. The nominal vehicle file is the "
    "controller's belief."
)

CONTROLLERS = CONTROLLER_NAMES
DEPRECATED = {"--vehicle": "--nominal", "--rate": "--control-rate"}
EXIT_BAD_INPUT = 1
EXIT_USAGE = 2


def _connect_url(text: str) -> str:
    from companion.connect_url import ConnectUrlError, check_connect_url

    try:
        return check_connect_url(text)
    except ConnectUrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``companion fly``."""
    from companion.flood_probe import FLOOD_PROBE_EVERY_TICKS
    from companion.link import AUTOPILOT_AUTO, AUTOPILOT_CHOICES, DEFAULT_URL

    parser.add_argument(
        "--connect",
        type=_connect_url,
        default=DEFAULT_URL,
        metavar="URL",
        help="pymavlink connection: udpin:HOST:PORT (listen: the vehicle sends first), "
        "udpout:HOST:PORT (send first), tcp:HOST:PORT or a serial device",
    )
    parser.add_argument(
        "--baud", type=arguments.baud, default=57600, help="serial baud rate, bit/s"
    )
    parser.add_argument(
        "--controller",
        default="inverse-dynamics",
        metavar="NAME",
        help="inverse-dynamics (eq 9-13) or state-feedback (eq 14); or MODULE:FACTORY, a "
        "callable (vehicle, adaptive) -> Controller",
    )
    parser.add_argument(
        "--adaptive",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="identify mass and inertia on-line and fly on the estimate",
    )
    parser.add_argument(
        "--output",
        choices=("motors", "attitude"),
        default="motors",
        help="motors: HIL_ACTUATOR_CONTROLS per motor (full identification; PX4 SITL only, "
        "refused on ArduPilot); attitude: SET_ATTITUDE_TARGET with normalised thrust (mass "
        "and inertia from the stack's motor outputs, see --motor-outputs)",
    )
    parser.add_argument(
        "--autopilot",
        choices=AUTOPILOT_CHOICES,
        default=AUTOPILOT_AUTO,
        help="flight stack: auto (from the vehicle's HEARTBEAT.autopilot), px4 (OFFBOARD) or "
        "ardupilot (ArduCopter GUIDED)",
    )
    parser.add_argument(
        "--nominal",
        metavar="FILE",
        help="nominal vehicle file, the controller's belief (default: the shipped paper_nominal)",
    )
    add_motor_output_arguments(parser)
    parser.add_argument(
        "--write-rate-params",
        metavar="FILE",
        help="write the flight controller's rate-loop gains scaled to the identified inertia: "
        "a QGroundControl .params file (PX4) or a Mission Planner .parm file (ArduPilot), "
        "for review; nothing is set on the vehicle",
    )
    parser.add_argument(
        "--apply-rate-params",
        action="store_true",
        help="after the flight (landed, disarmed), set those rate-loop gains on the vehicle "
        "with PARAM_SET and read each one back; off unless given",
    )
    parser.add_argument(
        "--param-error",
        type=arguments.param_error,
        default=0.0,
        metavar="E",
        help="relative error of the belief: its mass and inertia scaled by 1+E (0.3: 30 %% "
        "too heavy)",
    )
    parser.add_argument(
        "--duration",
        type=arguments.duration,
        metavar="S",
        help="trajectory time in s (hold + eights + ramp; default one eight)",
    )
    arguments.add_figure_eight(parser)
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="flag HIL_ACTUATOR_CONTROLS as lock-step (a lock-step simulator)",
    )
    parser.add_argument(
        "--wait",
        type=arguments.duration,
        default=30.0,
        metavar="S",
        help="wait for the vehicle's heartbeat, s",
    )
    parser.add_argument(
        "--stale-timeout",
        type=arguments.positive,
        default=1.0,
        metavar="S",
        help="wall seconds without fresh telemetry before the failsafe",
    )
    parser.add_argument(
        "--flood-probe",
        type=arguments.flood_probe,
        default=FLOOD_PROBE_EVERY_TICKS,
        metavar="N",
        help="motor path in real time without signing: leave one state in N unanswered, so "
        "that a third party's per-motor flood that loses every race to our commands is "
        "flown for a period and seen; 0: never (default %(default)s)",
    )
    parser.add_argument(
        "--log", metavar="PATH", help="write PATH.tlog (all MAVLink) and PATH.csv (per tick)"
    )
    add_signing_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_motor_output_arguments(parser: argparse.ArgumentParser) -> None:
    """``--motor-outputs`` and ``--motor-output-rate``: what the attitude path identifies
    from (``companion fly`` and ``companion demo``)."""
    from companion.runtime.config import MOTOR_OUTPUTS_AUTO, MOTOR_OUTPUTS_CHOICES

    parser.add_argument(
        "--motor-outputs",
        choices=MOTOR_OUTPUTS_CHOICES,
        default=MOTOR_OUTPUTS_AUTO,
        help="attitude path: what to identify mass and inertia from. auto asks for the "
        "stack's motor outputs (PX4 ACTUATOR_OUTPUT_STATUS and ESC_STATUS, ArduPilot "
        "SERVO_OUTPUT_RAW) and takes PWM from 45 Hz, else the rotor speeds, else slower PWM; "
        "pwm only the PWM reports; rpm only the rotor speeds (ESC_STATUS); each needs >= 20 Hz, "
        "else (and with off) the mass only is identified",
    )
    parser.add_argument(
        "--motor-output-rate",
        type=arguments.control_rate,
        default=250.0,
        metavar="HZ",
        help="rate asked for the motor outputs (MAV_CMD_SET_MESSAGE_INTERVAL), Hz",
    )


def add_signing_argument(parser: argparse.ArgumentParser) -> None:
    """``--signing-key FILE``: MAVLink 2 signing with the vehicle."""
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: sign every frame and accept only frames signed with the "
        "32-byte key in FILE (64 hexadecimal digits, readable by its owner only); unsigned "
        "and wrongly signed frames are dropped and counted",
    )


def flight_options(**given: Any) -> argparse.Namespace:
    """The options of ``companion fly`` at their defaults, with ``given`` in place (for a
    caller that flies without a command line: ``companion demo``); an unknown name is a
    TypeError, as a misspelt keyword argument."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    options = parser.parse_args([])
    unknown = sorted(set(given) - set(vars(options)))
    if unknown:
        raise TypeError(f"not options of companion fly: {', '.join(unknown)}")
    vars(options).update(given)
    return options


def link_signing(path: str | None) -> Any:
    """The :class:`~companion.signing.LinkSigning` of ``--signing-key`` (None without one);
    a bad key file is an :class:`InputError`."""
    if not path:
        return None
    from companion.signing import LinkSigning, load_key

    try:
        return LinkSigning(load_key(path))
    except CompanionError as exc:
        raise InputError(str(exc)) from exc


def _factory(name: str, output: str) -> Any:
    """The (vehicle, adaptive) -> Controller factory for ``--controller``."""
    if name in CONTROLLERS:
        from companion.controllers import make_controller

        def build(vehicle: Any, adaptive: bool) -> Any:
            options = {"mass_only": True} if adaptive and output == "attitude" else {}
            return make_controller(name, vehicle, adaptive, **options)

        return build
    module_name, sep, attr = name.partition(":")
    if not sep or not module_name or not attr:
        raise InputError(f"--controller must be one of {', '.join(CONTROLLERS)} or MODULE:FACTORY")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"--controller {name}: {exc}") from exc


def _applied_factory(name: str) -> Any:
    """The (vehicle, kind) -> adaptive law fed with the vehicle's motor outputs, for a
    built-in ``--controller`` (None for MODULE:FACTORY: the attitude path then identifies
    the mass only)."""
    if name not in CONTROLLERS:
        return None
    from companion.controllers import make_controller
    from companion.identification import IdentifierConfig
    from companion.motor_outputs import identifier_for_motor_outputs

    def build(vehicle: Any, kind: str) -> Any:
        ident = identifier_for_motor_outputs(IdentifierConfig(), kind)
        return make_controller(name, vehicle, True, applied_input=True, identifier=ident)

    return build


def trajectory_for(duration_s: float | None, size_m: float, period_s: float, altitude_m: float):
    """The figure-eight; ``duration_s`` sets the (possibly fractional) number of laps."""
    from companion.trajectory import FigureEight

    base = FigureEight(size_m=size_m, period_s=period_s, altitude_m=altitude_m)
    if duration_s is None:
        return base
    laps = (duration_s - base.hold_s - base.ramp_s) / period_s
    if not math.isfinite(laps) or laps * period_s < base.ramp_s:
        raise InputError(
            f"--duration {duration_s:g} s is too short: at least {base.hold_s + 2 * base.ramp_s:g} s"
        )
    return FigureEight(size_m=size_m, period_s=period_s, altitude_m=altitude_m, laps=laps)


def summary_lines(result: dict[str, Any]) -> list[str]:
    """A human summary of a flight's JSON result."""
    from companion.evaluation import saturation_line

    def num(key: str, fmt: str) -> str:
        value = result.get(key)
        return "n/a" if value is None else format(value, fmt)

    lines = [
        f"outcome: {result['outcome']}",
        f"tracking (trajectory): rms {num('rms_position_error_m', '.4f')} m, "
        f"max {num('max_position_error_m', '.4f')} m",
        f"time: {num('sim_s', '.2f')} s simulated/flown in {num('wall_s', '.2f')} s wall "
        f"(x{num('realtime_factor', '.1f')}), overruns {result['overruns']}",
        f"saturation: {num('saturation_fraction', '.3f')} of trajectory ticks",
    ]
    if result.get("saturation_s") is not None:
        lines.append(saturation_line(result["saturation_s"]))
    ident = result.get("identified")
    truth = result.get("truth")
    if ident is not None:
        lines.append(f"identified mass: {ident['mass_kg']:.4f} kg")
        if truth is not None:
            lines.append(f"true mass:       {truth['mass_kg']:.4f} kg")
        names = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
        idx = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
        for n, (i, j) in zip(names, idx, strict=True):
            row = f"identified {n}: {ident['inertia_kg_m2'][i][j]: .6f} kg m^2"
            if truth is not None:
                row += f"   true {truth['inertia_kg_m2'][i][j]: .6f}"
            lines.append(row)
    err = result.get("identification_error_pct")
    if err is not None:
        lines.append(
            "identification error: mass {mass:.2f} %, principal max {principal_max:.2f} %, "
            "products max {product_max:.2f} %, tensor norm {tensor_norm:.2f} %".format(**err)
        )
    outputs = result.get("motor_outputs")
    if outputs is not None:
        if outputs["used"]:
            lines.append(
                f"motor outputs: {outputs['message']} at {outputs['rate_hz']:.0f} Hz "
                f"({outputs['kind']}), {outputs.get('paired', 0)} periods identified from"
            )
        else:
            lines.append("motor outputs: none usable, the mass only identified")
    for event in result.get("failsafes", []):
        lines.append(f"failsafe: {event['kind']} ({event['detail']}) -> {event['action']}")
    return lines


def fly(
    args: argparse.Namespace,
    truth: Any = None,
    link: Any = None,
    wall_clock: Callable[[], float] = time.monotonic,
) -> tuple[int, dict[str, Any]]:
    """Run one flight from parsed options; returns (exit code, JSON result).

    ``truth`` (a Vehicle) only adds the comparison to the result; the controller never sees
    it. ``link`` is an already open :class:`~companion.link.Link` (``--connect`` is then
    ignored, and the link is not logged unless it was opened with the log). ``wall_clock``
    is the flight loop's wall clock (s)."""
    from companion.flightlog import FlightLog
    from companion.link import Link
    from companion.runtime import FlightConfig, FlightRuntime
    from companion.vehicle import default_nominal_path, load_vehicle

    try:
        nominal = load_vehicle(args.nominal or default_nominal_path())
        if args.param_error:
            nominal = nominal.with_param_error(args.param_error)
    except CompanionError as exc:
        raise InputError(str(exc)) from exc
    try:
        factory = _factory(args.controller, args.output)
        trajectory = trajectory_for(args.duration, args.size, args.period, args.altitude)
        config = FlightConfig(
            output=args.output,
            rate_hz=args.control_rate,
            adaptive=args.adaptive,
            lockstep=args.lockstep,
            stale_timeout_wall_s=args.stale_timeout,
            autopilot=args.autopilot,
            motor_outputs=args.motor_outputs,
            motor_output_rate_hz=args.motor_output_rate,
            flood_probe_every_ticks=args.flood_probe,
        )
    except CompanionError as exc:
        raise InputError(str(exc)) from exc
    log = None
    if args.log and link is None:
        try:
            log = FlightLog(args.log, sim_time=args.lockstep)
        except CompanionError as exc:
            raise InputError(str(exc)) from exc
    if link is None:
        try:
            link = Link(
                args.connect,
                baud=args.baud,
                log=log,
                signing=link_signing(args.signing_key),
            )
        except CompanionError as exc:
            if log is not None:
                log.close()
            raise InputError(str(exc)) from exc
    else:
        log = link.log
    try:
        runtime = FlightRuntime(
            link, nominal, trajectory, factory, config, log=log, wall_clock=wall_clock,
            applied_factory=_applied_factory(args.controller),
        )  # fmt: skip
        report = runtime.run(wait_vehicle_s=args.wait, freeze_gc=True)
        if args.apply_rate_params:
            why_not = inertia_not_identified(
                args.output, args.adaptive, report.extra.get("motor_outputs")
            )
            report.extra["rate_params_applied"] = apply_rate_params(link, report, nominal, why_not)
    finally:
        link.close()
        if log is not None:
            log.close()
    if truth is not None:
        report.truth = (truth.mass_kg, truth.inertia_kg_m2)
    result = report.as_json()
    result.update(
        controller=args.controller,
        adaptive=args.adaptive,
        output=args.output,
        param_error=args.param_error,
        nominal={"mass_kg": nominal.mass_kg, "inertia_kg_m2": nominal.inertia_kg_m2.tolist()},
        log=None if log is None else {"tlog": str(log.tlog_path), "csv": str(log.table_path)},
    )
    return report.exit_code, result


class InputError(CompanionError):
    """Bad options or files: reported as one line, exit code 1."""


def run(args: argparse.Namespace) -> int:
    """Entry point of ``companion fly``."""
    path = args.write_rate_params
    if path and not Path(path).resolve().parent.is_dir():
        # said before anything is armed, not after the flight the file was for
        print(
            f"companion fly: --write-rate-params {path}: folder {Path(path).parent} does not exist",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    try:
        code, result = fly(args)
    except CompanionError as exc:
        print(f"companion fly: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if path:
        result["rate_params"] = write_rate_params(path, result)
    if args.json:
        print(json.dumps(finite_or_none(result), allow_nan=False, default=_json_default))
    elif no_vehicle(result):
        # nothing flew: the failsafe line already said why; an all-n/a summary adds nothing
        event = result["failsafes"][0]
        print(f"companion fly: {event['detail']}; nothing flown", file=sys.stderr)
    else:
        print("\n".join(summary_lines(result)))
    return code


def no_vehicle(result: dict[str, Any]) -> bool:
    """True when the flight ended before any vehicle answered."""
    failsafes = result.get("failsafes", [])
    return bool(failsafes) and failsafes[0]["kind"] == "no vehicle"


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")

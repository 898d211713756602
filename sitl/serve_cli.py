"""``sitl serve``: a simulated PX4 quadrotor answering MAVLink on UDP."""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import sys
import time
from types import FrameType

from companion import arguments
from companion.errors import CompanionError
from sitl.errors import CliError, SitlError

os.environ.setdefault("MAVLINK20", "1")

from companion.signing import load_key
from companion.vehicle import default_truth_path, load_vehicle
from sitl import fc as fcm
from sitl.sensors import SensorConfig
from sitl.server import (
    DEFAULT_FC_RATE_HZ,
    DEFAULT_LOCKSTEP_RATE_HZ,
    DEFAULT_LOCKSTEP_TIMEOUT_S,
    MavlinkServer,
    ServerConfig,
    Simulation,
    parse_endpoint,
)
from sitl.wind import REFERENCE_HEIGHT_M, WindConfig

DESCRIPTION = (
    "Simulated PX4-like asymmetric quadcopter (plant, wind, sensors, flight controller) that "
    "answers MAVLink 2 on UDP as system 1, component 1. Prints a ready line on stdout once "
    "the sockets are bound."
)
DEFAULT_ENDPOINT = "udpout:127.0.0.1:14540"
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
DEPRECATED = {"--vehicle": "--truth", "--lockstep-rate": "--control-rate"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``sitl serve``."""
    parser.add_argument(
        "--mavlink",
        action="append",
        metavar="ENDPOINT",
        help="udpout:HOST:PORT (push, as PX4 to offboard APIs) or udpin:HOST:PORT (listen and "
        "answer the first peers that sent valid frames); repeatable; default "
        f"{DEFAULT_ENDPOINT}",
    )
    parser.add_argument(
        "--trust-sysid",
        action="append",
        type=int,
        default=[],
        metavar="N",
        help="obey commands, parameters and setpoints only from MAVLink system id N (the "
        "companion's, the ground station's); repeatable; default: any system id, as PX4",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: sign every frame and accept only frames signed with the "
        "32-byte secret in FILE (64 hexadecimal digits, readable by its owner only)",
    )
    parser.add_argument(
        "--truth", metavar="FILE", help="truth vehicle file (default: the shipped paper_truth)"
    )
    parser.add_argument(
        "--wind-speed",
        type=arguments.non_negative,
        default=0.0,
        metavar="M_S",
        help=f"mean wind speed in m/s at the reference height {REFERENCE_HEIGHT_M:.2f} m (20 ft), "
        "log profile below and above",
    )
    parser.add_argument(
        "--wind-heading",
        type=arguments.finite,
        default=0.0,
        metavar="DEG",
        help="direction the wind blows FROM, degrees clockwise from north",
    )
    parser.add_argument(
        "--turbulence", choices=TURBULENCE_LEVELS, default="none", help="Dryden turbulence level"
    )
    parser.add_argument(
        "--seed", type=arguments.seed, default=0, help="seed of every random stream"
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="advance one control period per setpoint received (deterministic for a seed)",
    )
    parser.add_argument(
        "--control-rate",
        type=arguments.control_rate,
        default=DEFAULT_LOCKSTEP_RATE_HZ,
        metavar="HZ",
        help="control rate of the lock-step, Hz: one period per setpoint",
    )
    parser.add_argument(
        "--lockstep-timeout",
        type=arguments.positive,
        default=DEFAULT_LOCKSTEP_TIMEOUT_S,
        metavar="S",
        help=(
            "wall seconds without setpoints while armed before the lock-step runs in real time "
            "(long: the clock stands still meanwhile)"
        ),
    )
    parser.add_argument(
        "--speed", type=arguments.positive, default=1.0, metavar="X", help="real-time speed factor"
    )
    parser.add_argument(
        "--physics-rate",
        type=arguments.control_rate,
        default=1000.0,
        metavar="HZ",
        help="physics step rate, Hz",
    )
    parser.add_argument(
        "--fc-rate",
        type=arguments.control_rate,
        default=DEFAULT_FC_RATE_HZ,
        metavar="HZ",
        help="flight-controller loop rate, Hz",
    )
    parser.add_argument(
        "--duration",
        type=arguments.duration,
        metavar="S",
        help="stop after this much simulated time, s",
    )
    parser.add_argument(
        "--sensor-noise",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="sensor noise and biases (--no-sensor-noise: ideal sensors)",
    )
    parser.add_argument(
        "--start-airborne",
        action="store_true",
        help="start hovering, armed, in Hold (AUTO.LOITER) at --start-altitude",
    )
    parser.add_argument(
        "--start-altitude",
        type=arguments.distance,
        default=2.0,
        metavar="M",
        help="height of the --start-airborne hover, m",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"flight-controller parameter ({', '.join(sorted(fcm.PARAM_SPECS))})",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the ready line, and the counters at exit, as JSON objects on stdout",
    )


def _params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise CliError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError as exc:
            raise CliError(f"--param {item!r}: {value!r} is not a number") from exc
    return out


def build_server(args: argparse.Namespace) -> MavlinkServer:
    """The simulation and server ``args`` describe (sockets not yet bound)."""
    for name in ("wind_speed", "wind_heading", "speed", "physics_rate", "fc_rate"):
        if not math.isfinite(getattr(args, name)):
            raise CliError(f"--{name.replace('_', '-')} must be finite")
    if args.wind_speed < 0.0:
        raise CliError("--wind-speed must be >= 0")
    vehicle = load_vehicle(args.truth or default_truth_path())
    wind = WindConfig.preset(args.turbulence, args.wind_speed, math.radians(args.wind_heading))
    sensors = SensorConfig() if args.sensor_noise else SensorConfig.ideal()
    sim = Simulation(
        vehicle,
        physics_rate_hz=args.physics_rate,
        fc_rate_hz=args.fc_rate,
        wind_config=wind,
        sensor_config=sensors,
        seed=args.seed,
        start_airborne=args.start_airborne,
        start_altitude_m=args.start_altitude,
        fc_params=_params(args.param),
    )
    config = ServerConfig(
        endpoints=tuple(parse_endpoint(e) for e in (args.mavlink or [DEFAULT_ENDPOINT])),
        lockstep=args.lockstep,
        lockstep_rate_hz=args.control_rate,
        lockstep_timeout_s=args.lockstep_timeout,
        speed=args.speed,
        duration_s=args.duration,
        trusted_sysids=frozenset(args.trust_sysid),
        signing_key=load_key(args.signing_key) if args.signing_key else None,
    )
    return MavlinkServer(sim, config)


def run(args: argparse.Namespace) -> int:
    """Serve until the duration ends (exit 0), SIGINT/SIGTERM (0) or a start-up error (2)."""
    try:
        server = build_server(args)
        endpoints = server.open()
    except (SitlError, CompanionError) as exc:
        print(f"sitl serve: error: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: FrameType | None) -> None:
        server.stop()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    if args.json:
        ready = {
            "ready": True,
            "endpoints": endpoints,
            "lockstep": bool(args.lockstep),
            "lockstep_rate_hz": args.control_rate,
            "physics_rate_hz": args.physics_rate,
            "system_id": 1,
            "component_id": 1,
            "trusted_sysids": sorted(args.trust_sysid),
            "signing": bool(args.signing_key),
        }
        print(json.dumps(ready), flush=True)
    else:
        print(server.ready_line, flush=True)
    # everything built so far lives until exit: keep it out of the collector's full passes,
    # which would otherwise rescan the MAVLink dialect's tables every few thousand periods
    gc.freeze()
    wall0 = time.monotonic()
    try:
        status = server.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        server.close()
    wall = time.monotonic() - wall0
    sim_t = server.sim.t_s
    st = server.stats
    print(
        f"sitl: stopped at t={sim_t:.3f} s simulated after {wall:.2f} s wall "
        f"(x{sim_t / wall if wall > 0 else 0.0:.1f}), {st.messages} messages in, "
        f"{st.bad_frames} bad frames, {st.rejected_setpoints} rejected setpoints, "
        f"{st.untrusted} from untrusted systems, {st.signing.rejected} failed signing, "
        f"{server.clock.overruns} overruns",
        file=sys.stderr,
        flush=True,
    )
    if args.json:
        summary = {
            "stopped": True,
            "t_s": sim_t,
            "wall_s": wall,
            "overruns": server.clock.overruns,
            "stats": st.as_dict(),
        }
        print(json.dumps(summary), flush=True)
    return status

"""Options and error handling shared by the bench's subcommands (a thin shell)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from bench.arming import terminate_on_sigterm
from bench.client import (
    BAUD,
    READY_TIMEOUT_S,
    REPLY_TIMEOUT_S,
    SAMPLE_TIMEOUT_S,
    STUCK_WINDOW_S,
    WINDOW_CLOCKS,
    BenchClient,
    Limits,
)
from bench.errors import ArmingRefusedError, BenchError, TerminatedError
from bench.sweep import SweepSettings
from companion import arguments
from companion.errors import CompanionError

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


def add_port(parser: argparse.ArgumentParser) -> None:
    """--port and the link's settings."""
    parser.add_argument(
        "--port", required=True, help="serial device (/dev/ttyUSB0) or a pty from bench emulate"
    )
    parser.add_argument(
        "--baud", type=arguments.baud, default=BAUD, help=f"baud rate (default {BAUD})"
    )
    parser.add_argument(
        "--ready-timeout",
        type=arguments.positive,
        default=READY_TIMEOUT_S,
        help="seconds the handshake may take after opening (default %(default)s)",
    )
    parser.add_argument(
        "--stream-period-ms",
        type=arguments.stream_period_ms,
        default=None,
        help="sample period asked of the board, ms (default: the shortest the link carries"
        " at --baud; the board may hold a longer one and says so)",
    )
    parser.add_argument(
        "--sample-timeout",
        type=arguments.positive,
        default=SAMPLE_TIMEOUT_S,
        help="stop if no sample arrives for this many seconds (default %(default)s)",
    )
    parser.add_argument(
        "--stuck-window",
        type=arguments.positive,
        default=STUCK_WINDOW_S,
        help="stop if a sensor repeats one count this long while a motor runs (default %(default)s)",
    )
    parser.add_argument(
        "--reply-timeout",
        type=arguments.positive,
        default=REPLY_TIMEOUT_S,
        help="stop if the board does not answer a command within this many seconds"
        " (default %(default)s)",
    )
    parser.add_argument(
        "--window-clock",
        choices=WINDOW_CLOCKS,
        default="board",
        help="what times the settle, average and tare windows and the ramps: the board's"
        " sample timestamps (default; a busy computer or a board slower than real time, as"
        " a simulated one, then changes no window), this computer's clock, or 'step': this"
        " computer steps the clock of a lock-step virtual rig (bench emulate --lockstep)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def add_limits(parser: argparse.ArgumentParser) -> None:
    """Safety limits and the arming confirmation."""
    parser.add_argument(
        "--max-pwm", type=arguments.pwm_us, default=2000, help="PWM limit, us (default 2000)"
    )
    parser.add_argument(
        "--min-pwm", type=arguments.pwm_us, default=1000, help="motor-off PWM, us (default 1000)"
    )
    parser.add_argument(
        "--max-thrust", type=arguments.positive, default=None, help="thrust limit, N"
    )
    parser.add_argument(
        "--max-current", type=arguments.positive, default=None, help="current limit, A"
    )
    parser.add_argument(
        "--slew",
        type=arguments.positive,
        default=1000.0,
        help="PWM slew limit, us/s (default %(default)s)",
    )
    parser.add_argument("--yes", action="store_true", help="arm without asking to type yes")


def add_sweep(parser: argparse.ArgumentParser) -> None:
    """Sweep range and windows."""
    d = SweepSettings()
    parser.add_argument(
        "--pwm-start", type=arguments.pwm_us, default=d.pwm_start_us, help="first step, us"
    )
    parser.add_argument(
        "--pwm-stop", type=arguments.pwm_us, default=d.pwm_stop_us, help="top step, us"
    )
    parser.add_argument(
        "--pwm-step", type=arguments.pwm_step_us, default=d.pwm_step_us, help="step, us"
    )
    parser.add_argument(
        "--settle", type=arguments.duration, default=d.settle_s, help="settle window, s"
    )
    parser.add_argument(
        "--average", type=arguments.duration, default=d.average_s, help="averaging window, s"
    )
    parser.add_argument("--tare", type=arguments.duration, default=d.tare_s, help="tare window, s")
    parser.add_argument(
        "--motors", default=",".join(map(str, d.motors)), help="motors to sweep (default 1,2,3,4)"
    )
    parser.add_argument(
        "--dwell",
        type=arguments.number(at_least=0.0, at_most=arguments.MAX_DURATION_S),
        default=d.dwell_s,
        help="hold each motor this long before its steps, s, so that the fit measures the"
        " force sensors' creep and takes it out (about their creep time constant, a minute"
        " for FSR-402s; default 0: no dwell, no creep correction)",
    )
    parser.add_argument(
        "--dwell-pwm",
        type=arguments.pwm_us,
        default=None,
        help="where the dwell holds the motor, us (default: the step nearest mid-range)",
    )


def sweep_settings(args: argparse.Namespace) -> SweepSettings:
    """Settings from parsed options."""
    try:
        motors = tuple(int(m) for m in args.motors.split(","))
    except ValueError as exc:
        raise BenchError(f"--motors: expected e.g. 1,2,3,4, got {args.motors!r}") from exc
    settings = SweepSettings(
        args.pwm_start,
        args.pwm_stop,
        args.pwm_step,
        args.settle,
        args.average,
        args.tare,
        motors,
        args.dwell,
        args.dwell_pwm,
    )
    settings.validate()
    return settings


def limits(args: argparse.Namespace) -> Limits:
    """Limits from parsed options."""
    if not args.min_pwm < args.max_pwm:
        raise BenchError(f"--min-pwm {args.min_pwm} must be below --max-pwm {args.max_pwm}")
    return Limits(args.min_pwm, args.max_pwm, args.max_thrust, args.max_current, args.slew)


def open_client(args: argparse.Namespace, *, with_limits: bool = True) -> BenchClient:
    """Open the port, handshake, start the stream; with the limits of :func:`add_limits`'s
    options unless ``with_limits`` is False (a command that runs no motor has none)."""
    client = BenchClient.open(
        args.port,
        limits(args) if with_limits else None,
        baud=args.baud,
        ready_timeout_s=args.ready_timeout,
        sample_timeout_s=args.sample_timeout,
        stuck_window_s=args.stuck_window,
        reply_timeout_s=args.reply_timeout,
        window_clock=args.window_clock,
    )
    try:
        client.stream(args.stream_period_ms)
    except BaseException:
        client.close()
        raise
    return client


def guarded(body: Callable[[], int]) -> int:
    """Run a command body; every way out is a clear message and an exit code.

    The body opens its client in a ``with`` block, so the motor is stopped before we get
    here on any exception."""
    try:
        with terminate_on_sigterm():
            return body()
    except ArmingRefusedError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except TerminatedError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("bench: interrupted (Ctrl-C); motor stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (BenchError, CompanionError) as exc:
        print(f"bench: error: {exc}", file=sys.stderr)
        return EXIT_ERROR

"""Range-checked option types shared by the console scripts (``companion``, ``sitl``, ``bench``).

Each factory returns an argparse ``type``: a bad value (not a number, NaN or infinite, out of
range) becomes argparse's one-line usage error naming the option, before anything starts, so
nothing is armed or flown on it.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from companion.connect_url import PORT_MAX

MAX_SEED = 2**64 - 1
"""numpy's generators take any non-negative seed; a 64-bit one is plenty and prints."""


def _fmt(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _bounds_text(above: float | None, at_least: float | None, at_most: float | None) -> str:
    parts = []
    if above is not None:
        parts.append(f"> {_fmt(above)}")
    if at_least is not None:
        parts.append(f">= {_fmt(at_least)}")
    if at_most is not None:
        parts.append(f"<= {_fmt(at_most)}")
    return " and ".join(parts)


def number(
    *, above: float | None = None, at_least: float | None = None, at_most: float | None = None
) -> Callable[[str], float]:
    """A finite float within the bounds given (``above`` is exclusive, the others inclusive)."""
    bounds = _bounds_text(above, at_least, at_most)
    wanted = "a finite number" + (f" {bounds}" if bounds else "")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}") from None
        ok = math.isfinite(value)
        ok = ok and (above is None or value > above)
        ok = ok and (at_least is None or value >= at_least)
        ok = ok and (at_most is None or value <= at_most)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def integer(*, at_least: int | None = None, at_most: int | None = None) -> Callable[[str], int]:
    """An integer within the bounds given (inclusive)."""
    bounds = _bounds_text(None, at_least, at_most)
    wanted = "an integer" + (f" {bounds}" if bounds else "")

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}") from None
        if (at_least is not None and value < at_least) or (at_most is not None and value > at_most):
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


positive = number(above=0.0)
"""A finite number > 0 (durations, rates, sizes, timeouts)."""
non_negative = number(at_least=0.0)
"""A finite number >= 0 (wind speeds, margins)."""
finite = number()
"""Any finite number (headings, offsets)."""
port = integer(at_least=1, at_most=PORT_MAX)
"""A UDP or TCP port, 1..65535."""
seed = integer(at_least=0, at_most=MAX_SEED)
"""A random seed, 0..2**64-1."""
param_error = number(above=-1.0, at_most=10.0)
"""A belief's relative mass and inertia error E (the belief is 1+E times the file's)."""
baud = integer(at_least=1, at_most=10_000_000)
"""A serial baud rate."""
MAX_CONTROL_RATE_HZ = 10_000.0
control_rate = number(above=0.0, at_most=MAX_CONTROL_RATE_HZ)
"""A control or simulation rate, Hz."""
MAX_DISTANCE_M = 1000.0
distance = number(above=0.0, at_most=MAX_DISTANCE_M)
"""A trajectory's size or altitude, m: within the telemetry gate's local bounds."""
MAX_DURATION_S = 86_400.0
duration = number(above=0.0, at_most=MAX_DURATION_S)
"""A flight's or a wait's length, s (a day at most)."""
MAX_WORKERS = 1024
workers = integer(at_least=1, at_most=MAX_WORKERS)
"""A number of worker processes."""
MAX_PWM_US = 3000
pwm_us = integer(at_least=0, at_most=MAX_PWM_US)
"""A PWM pulse width, us."""
pwm_step_us = integer(at_least=1, at_most=MAX_PWM_US)
"""A PWM step, us."""
stream_period_ms = integer(at_least=1, at_most=60_000)
"""A sample period, ms."""
MAX_FLOOD_PROBE_TICKS = 10_000


def flood_probe(text: str) -> int:
    """Control ticks per state left unanswered: 0 (never) or 2..10000 (1 would answer none)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value != 0 and not 2 <= value <= MAX_FLOOD_PROBE_TICKS:
        raise argparse.ArgumentTypeError(
            f"must be 0 (never) or an integer from 2 to {MAX_FLOOD_PROBE_TICKS}, got {text!r}"
        )
    return value


MAX_TIME_SCALE = 1000.0
time_scale = number(above=0.0, at_most=MAX_TIME_SCALE)
"""Simulated seconds per wall second."""


def add_figure_eight(parser: argparse.ArgumentParser) -> None:
    """The figure-eight and control-rate options ``companion fly`` and ``companion demo``
    share."""
    parser.add_argument(
        "--size", type=distance, default=3.0, metavar="M", help="eight's extent north, m"
    )
    parser.add_argument(
        "--period", type=positive, default=8.0, metavar="S", help="one eight at speed, s"
    )
    parser.add_argument(
        "--altitude", type=distance, default=1.5, metavar="M", help="eight's height, m"
    )
    parser.add_argument(
        "--control-rate",
        type=control_rate,
        default=250.0,
        metavar="HZ",
        help="control rate, Hz",
    )

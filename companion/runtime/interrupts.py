"""Interrupts of a flight (SIGINT, SIGTERM, or :meth:`Interrupts.interrupt`): the count the
signal handlers raise while the flight flies, and what the control loop does on one in each
phase (:func:`interrupt_step`, a :data:`companion.runtime.phase.Step` the runtime applies on
its one transition path).

The first interrupt lands and disarms (disarms while arming; stops before take-off); a
second asks the vehicle to land by itself. The signal handler only counts: the loop acts on
the count between its ticks.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

from companion.runtime.config import EXIT_INTERRUPTED
from companion.runtime.phase import (
    AIRBORNE,
    Disarm,
    Finish,
    InterruptLand,
    Phase,
    Step,
    VehicleLand,
)

INTERRUPTED_SIGNALS = (signal.SIGINT, signal.SIGTERM)
LANDING_ON_INTERRUPT = frozenset({Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD})
"""The phases in which a first interrupt starts the landing."""
LANDING_ALREADY = frozenset({Phase.LANDING, Phase.DISARMING})
"""The phases in which a first interrupt changes nothing: the flight is ending already."""


class Interrupts:
    """The interrupts of one flight: how many came (:attr:`count`) and how many the loop has
    acted on (:attr:`handled`)."""

    def __init__(self) -> None:
        self.count = 0
        self.handled = 0

    def interrupt(self) -> None:
        """One more interrupt (safe from a signal handler or another thread: it only counts)."""
        self.count += 1

    @property
    def pending(self) -> bool:
        """An interrupt came that the loop has not acted on."""
        return self.count != self.handled

    def take(self) -> int:
        """Mark the interrupts so far handled; their count."""
        self.handled = self.count
        return self.count

    @contextlib.contextmanager
    def signals(self, install: bool = True) -> Iterator[None]:
        """While inside, SIGINT and SIGTERM count as interrupts (when ``install``; outside the
        main thread, where no handler can be set, nothing changes); the previous handlers
        come back on the way out."""
        previous = {}
        if install:
            for sig in INTERRUPTED_SIGNALS:
                with contextlib.suppress(ValueError):  # not the main thread
                    previous[sig] = signal.signal(sig, lambda _s, _f: self.interrupt())
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def interrupt_step(phase: Phase, count: int) -> Step:
    """What the loop does in ``phase`` on the ``count``-th interrupt of the flight."""
    if count >= 2:
        if phase in AIRBORNE or phase is Phase.DISARMING:
            return VehicleLand("interrupted twice", "second interrupt")
        return Finish(EXIT_INTERRUPTED, "interrupted")
    if phase in LANDING_ON_INTERRUPT:
        return InterruptLand("interrupted", "signal")
    if phase is Phase.ARMING:
        return Disarm()
    if phase in LANDING_ALREADY:
        return None
    return Finish(EXIT_INTERRUPTED, "interrupted before take-off")

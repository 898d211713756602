"""Interrupts of a flight (SIGINT, SIGTERM, or :meth:`FlightRuntime.interrupt`): the
handlers installed for the flight, and what the control loop does on one in each phase.

The first interrupt lands and disarms (disarms while arming; stops before take-off); a
second asks the vehicle to land by itself. The signal handler only counts: the loop acts on
the count between its ticks.
"""

from __future__ import annotations

import contextlib
import math
import signal
from typing import TYPE_CHECKING, Any

from companion.runtime.config import EXIT_INTERRUPTED
from companion.runtime.phase import AIRBORNE, Phase
from companion.runtime.report import FailsafeEvent

if TYPE_CHECKING:
    from companion.runtime.flight import FlightRuntime


class InterruptHandling:
    """The interrupt handling of :class:`~companion.runtime.flight.FlightRuntime` (its
    ``_interrupts`` count, raised by :meth:`interrupt`, and ``_handled_interrupts``)."""

    _interrupts: int
    _handled_interrupts: int

    def interrupt(self) -> None:
        """Ask the flight to land and disarm (a second call: ask the vehicle to land)."""
        self._interrupts += 1

    def _install_signals(self) -> dict[int, Any]:
        previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread
                previous[sig] = signal.signal(sig, lambda _s, _f: self.interrupt())
        return previous

    @staticmethod
    def _restore_signals(previous: dict[int, Any]) -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    def _handle_interrupts(self: FlightRuntime) -> None:
        if self._interrupts == self._handled_interrupts:
            return
        self._handled_interrupts = self._interrupts
        if self._interrupts >= 2:
            if self.phase in AIRBORNE or self.phase is Phase.DISARMING:
                self._vehicle_land("interrupted twice", "second interrupt")
            else:
                self._finish(EXIT_INTERRUPTED, "interrupted")
            return
        if self.phase in (Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD):
            assert self._last_state is not None
            self._say("interrupted: landing and disarming")
            self.report.failsafes.append(
                FailsafeEvent(self._last_state.t_s, "interrupted", "signal", "land and disarm")
            )
            self._pending_event = "interrupted: land and disarm"
            if self.phase is Phase.TRAJECTORY:
                self.laws.identified = self.laws.estimate()
            self._start_landing(self._last_state.t_s)
        elif self.phase is Phase.ARMING:
            # Arming may already be accepted: disarm rather than leave it spinning.
            self._set_phase(Phase.DISARMING)
            self.ground.enter_disarming(-math.inf, -math.inf)
        elif self.phase not in (Phase.LANDING, Phase.DISARMING):
            self._finish(EXIT_INTERRUPTED, "interrupted before take-off")

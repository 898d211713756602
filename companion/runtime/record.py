"""What a flight writes down as it flies: its messages on stderr, its failsafe events (in the
report, on stderr, to the vehicle as STATUSTEXT and on the flight log's next row) and each
control tick's row of the flight log's table.

:class:`FlightRecord` is the runtime's collaborator for this: it is told the vehicle time,
the phase and the wall time of each entry; it reads nothing of the runtime.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TextIO

from companion.control import ControlOutput, ParameterEstimate, TrajectoryPoint
from companion.flightlog import FlightLog
from companion.runtime.phase import Phase
from companion.runtime.report import FailsafeEvent, FlightReport, table_row_line
from companion.state import VehicleState


class FlightRecord:
    """The messages, failsafe events and log rows of one flight.

    ``report`` gets the failsafe events, ``log`` (None: no log) the rows, ``err`` the
    messages; ``send_statustext`` tells the vehicle of a failsafe event."""

    def __init__(
        self,
        report: FlightReport,
        log: FlightLog | None,
        err: TextIO,
        send_statustext: Callable[[str], None],
    ) -> None:
        self.report = report
        self.log = log
        self.err = err
        self._send_statustext = send_statustext
        self.pending_event = ""
        """The last event not yet on a log row (``kind: action``); empty when none."""

    def say(self, text: str) -> None:
        """A message on stderr."""
        print(f"companion: {text}", file=self.err, flush=True)

    def note(self, t_s: float | None, kind: str, detail: str, action: str) -> None:
        """A failsafe event at vehicle time ``t_s`` (None before the first state) in the
        report and on the log's next row."""
        self.report.failsafes.append(FailsafeEvent(t_s, kind, detail, action))
        self.pending_event = f"{kind}: {action}"

    def event(self, t_s: float | None, kind: str, detail: str, action: str) -> None:
        """A failsafe event (:meth:`note`), on stderr and to the vehicle as well."""
        self.note(t_s, kind, detail, action)
        self.say(f"FAILSAFE {kind}: {detail} -> {action}")
        self._send_statustext(f"companion {kind}: {action}")

    def row(
        self,
        state: VehicleState,
        ref: TrajectoryPoint,
        out: ControlOutput,
        cmds: list[float],
        thrust_norm: float,
        est: ParameterEstimate,
        phase: Phase,
        wall_s: float,
    ) -> None:
        """The log's row of a control tick in ``phase`` whose setpoint went out at wall
        time ``wall_s``, with the pending event; nothing without a log."""
        if self.log is None:
            return
        line = table_row_line(state, ref, out, cmds, thrust_norm, est, phase.value,
                              self.pending_event)  # fmt: skip
        self.log.row_line(line, wall_s)
        self.pending_event = ""

"""The identifier in flight, seen from the runtime: its estimate, confidence and health sent
to the ground station, and the failsafe when it or its flight law fails (the nominal
controller takes over, holds, then lands).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from companion.control import Controller, ControlOutput, ParameterEstimate
from companion.gcs_stream import identifier_report, named_values
from companion.link import mavlink
from companion.runtime.finite import estimate_is_finite
from companion.state import VehicleState

if TYPE_CHECKING:
    from companion.runtime.flight import FlightRuntime


class IdentificationHealth:
    """The identification report and failsafe of
    :class:`~companion.runtime.flight.FlightRuntime`."""

    def _report_identification(self: FlightRuntime, t_s: float, controller: Controller) -> None:
        """The identifier's estimate, confidence and health to the ground station
        (:mod:`companion.gcs_stream`); nothing for a controller without an identifier."""
        ident = controller.identifier
        if ident is None:
            return
        report = identifier_report(ident)
        self.link.send_named_values(round(t_s * 1000.0), named_values(report))
        for text in self._gcs_events.texts(report, t_s):
            self._say(text)
            self.link.send_statustext(text, mavlink.MAV_SEVERITY_INFO)

    def _identification_failsafe(
        self: FlightRuntime,
        state: VehicleState,
        step: tuple[ControlOutput, ParameterEstimate] | None,
    ) -> bool:
        """Swap to the nominal controller and hold; False when there is nothing to swap to."""
        laws = self.laws
        if laws.current is not laws.flight or laws.flight is None:
            self._vehicle_land("controller failure", f"{self.phase.value} controller: {laws.error}")
            return False
        if step is None:
            kind, detail = "controller failure", laws.error
        elif not estimate_is_finite(step[1]):
            kind, detail = "NaN estimate", "the identifier's estimate is not finite"
        else:
            kind, detail = "identifier unhealthy", "the identifier froze itself (diverging)"
            laws.identified = step[1]
        self._event(kind, detail, "identification stopped; nominal parameters; hold then land")
        laws.fall_back_to_nominal()
        self.report.extra["identifier_healthy"] = False
        self._start_hold(state.t_s)
        return True

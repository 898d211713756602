"""The identifier in flight, seen from the runtime: its estimate, confidence and health sent
to the ground station (:class:`IdentificationReporter`), and the failsafe when it or its
flight law fails (:func:`identification_failsafe`: the nominal controller takes over, holds,
then lands), as a :data:`companion.runtime.phase.Step` the runtime applies.
"""

from __future__ import annotations

from collections.abc import Callable

from companion.control import Controller, ControlOutput, ParameterEstimate
from companion.gcs_stream import EventWatch, StreamSchedule, identifier_report, named_values
from companion.link import Link, mavlink
from companion.runtime.finite import estimate_is_finite
from companion.runtime.laws import FlightLaws
from companion.runtime.phase import NominalHold, Phase, Step, VehicleLand

MS_PER_S = 1000.0


class IdentificationReporter:
    """Sends the flight law's identification to the ground station over ``link`` on the
    stream's schedule (NAMED_VALUE_FLOATs), and the events ``events`` notices as
    STATUSTEXTs, each also passed to ``say``."""

    def __init__(
        self,
        link: Link,
        say: Callable[[str], None],
        events: EventWatch | None = None,
        schedule: StreamSchedule | None = None,
    ) -> None:
        self.link = link
        self.say = say
        self.events = events or EventWatch()
        self.schedule = schedule or StreamSchedule()

    def report(self, t_s: float, controller: Controller) -> None:
        """At vehicle time ``t_s``, when the stream is due: the estimate, confidence and
        health of ``controller``'s identifier (:mod:`companion.gcs_stream`); nothing for a
        controller without one."""
        if not self.schedule.due(t_s):
            return
        ident = controller.identifier
        if ident is None:
            return
        report = identifier_report(ident)
        link = self.link
        link.send_named_values(round(t_s * MS_PER_S), named_values(report))
        for text in self.events.texts(report, t_s):
            self.say(text)
            link.send_statustext(text, mavlink.MAV_SEVERITY_INFO)


def identification_failsafe(
    phase: Phase, laws: FlightLaws, step: tuple[ControlOutput, ParameterEstimate] | None
) -> Step:
    """The failsafe when the law flying in ``phase`` failed (``step`` None: it raised or
    gave a non-finite command, the reason in ``laws.error``) or gave a non-finite or
    unhealthy estimate: the nominal law holds then lands
    (:class:`~companion.runtime.phase.NominalHold`); the vehicle's own landing when the law
    that failed is not the flight law, so there is nothing to fall back to."""
    if laws.current is not laws.flight or laws.flight is None:
        return VehicleLand("controller failure", f"{phase.value} controller: {laws.error}")
    if step is None:
        return NominalHold("controller failure", laws.error)
    if not estimate_is_finite(step[1]):
        return NominalHold("NaN estimate", "the identifier's estimate is not finite")
    return NominalHold("identifier unhealthy", "the identifier froze itself (diverging)", step[1])

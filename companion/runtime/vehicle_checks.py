"""The runtime's checks of the vehicle: its telemetry plausible (the telemetry gate), the
vehicle where the commands take it (obedience), its link alive and its telemetry fresh, and
its own judgement (the obedience watch). A failed check is a failsafe step
(:mod:`companion.runtime.failsafes`) applied on the runtime's one transition path.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from companion.control import TrajectoryPoint
from companion.runtime.failsafes import judged, lost_link, stale_telemetry
from companion.runtime.obedience import disobedience
from companion.state import VehicleState

if TYPE_CHECKING:
    from companion.runtime.flight import FlightRuntime


class VehicleChecks:
    """The vehicle checks of :class:`~companion.runtime.flight.FlightRuntime`."""

    def _believe(self: FlightRuntime, states: list[VehicleState], now: float) -> bool:
        """Pass fresh states through the plausibility gate; False (after the failsafe) when one
        fails."""
        gate = self._gate
        for state in states:
            verdict = gate.check(state, now)
            if not verdict.ok:
                self._distrust("implausible telemetry", verdict.reason)
                return False
        return True

    def _check_obeys(self: FlightRuntime, state: VehicleState, ref: TrajectoryPoint) -> bool:
        """Airborne: the vehicle is where the commands take it; False after the failsafe
        when it is not (:func:`~companion.runtime.obedience.disobedience`)."""
        cfg = self.config
        judgement = disobedience(state, ref, cfg.max_tilt_rad, cfg.max_tracking_error_m)
        if judgement is None:
            return True
        self._distrust(judgement.kind, judgement.detail)
        return False

    def _check_link(self: FlightRuntime, now: float, judge: bool = True) -> None:
        """The link alive and the telemetry fresh (wall clock), then, when ``judge``, the
        vehicle's own judgement (from what it sent)."""
        vehicle = self.link.vehicle
        if vehicle is None:
            return
        lost = lost_link(now, vehicle, self.config, self._airborne)
        if lost is not None:
            self._apply(lost)
            return
        self._apply(
            stale_telemetry(now, self._last_state_wall, self.config, self._airborne, self.phase)
        )
        if not judge:
            return
        judgement = self.obedience.judge(
            vehicle,
            self.profile,
            self.phase,
            self._airborne,
            self.airborne.landed_since is not None,
        )
        if judgement is not None:
            self._apply(judged(judgement, self.profile))

"""The runtime's checks of the vehicle: its telemetry plausible (the telemetry gate), the
vehicle where the commands take it (obedience), its link alive and its telemetry fresh, and
its own judgement (the obedience watch). A failed check is a failsafe step
(:mod:`companion.runtime.failsafes`) that the runtime applies on its one transition path.
"""

from __future__ import annotations

from companion.control import TrajectoryPoint
from companion.link import AutopilotProfile, VehicleInfo
from companion.runtime.config import FlightConfig
from companion.runtime.failsafes import judged, lost_link, stale_telemetry
from companion.runtime.obedience import ObedienceWatch, disobedience
from companion.runtime.phase import Distrust, Phase, Step
from companion.state import VehicleState
from companion.telemetry_gate import TelemetryGate


class VehicleChecks:
    """The checks of one flight's vehicle, each returning the failsafe step it calls for
    (None: all is well)."""

    def __init__(
        self, config: FlightConfig, gate: TelemetryGate, obedience: ObedienceWatch
    ) -> None:
        self.config = config
        self.gate = gate
        self.obedience = obedience
        # read at every control tick
        self._max_tilt_rad = config.max_tilt_rad
        self._max_tracking_error_m = config.max_tracking_error_m

    def implausible(self, states: list[VehicleState], now_s: float) -> Step:
        """Fresh ``states`` noticed at ``now_s`` (the wall clock) through the plausibility
        gate: :class:`~companion.runtime.phase.Distrust` at the first that fails."""
        gate = self.gate
        for state in states:
            verdict = gate.check(state, now_s)
            if not verdict.ok:
                return Distrust("implausible telemetry", verdict.reason)
        return None

    def disobeying(self, state: VehicleState, ref: TrajectoryPoint) -> Step:
        """Airborne: :class:`~companion.runtime.phase.Distrust` when the vehicle is not where
        the commands take it (:func:`~companion.runtime.obedience.disobedience`)."""
        judgement = disobedience(state, ref, self._max_tilt_rad, self._max_tracking_error_m)
        return None if judgement is None else Distrust(judgement.kind, judgement.detail)

    def link_step(
        self,
        vehicle: VehicleInfo | None,
        now_s: float,
        last_state_wall_s: float,
        phase: Phase,
        airborne: bool,
        profile: AutopilotProfile,
        touched_down: bool,
        judge: bool = True,
    ) -> Step:
        """At ``now_s`` (the wall clock), in ``phase``: the link to ``vehicle`` lost, else
        telemetry stale since ``last_state_wall_s``, else (when ``judge``; a lock-step flight
        judges them with the state of their step) what the vehicle's reports since the last
        call say (``touched_down``: the landing has seen the vehicle on the ground). Nothing
        before the vehicle is heard (``vehicle`` None)."""
        if vehicle is None:
            return None
        config = self.config
        step = lost_link(now_s, vehicle, config, airborne)
        if step is None:
            step = stale_telemetry(now_s, last_state_wall_s, config, airborne, phase)
        if step is not None:
            # Either ends the flight; the vehicle's reports no longer matter.
            return step
        if not judge:
            return None
        judgement = self.obedience.judge(vehicle, profile, phase, airborne, touched_down)
        return None if judgement is None else judged(judgement, profile)

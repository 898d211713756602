"""The failsafe policy of the flight shell: what a silent vehicle, stale telemetry and the
vehicle's own judgement mean in each phase, as the step the runtime takes
(:data:`companion.runtime.phase.Step`, applied on its one transition path).

In the air the companion cannot land a vehicle it no longer hears or sees, so it asks the
vehicle to land by itself; on the ground it stops. Times are the wall clock's (s): the
vehicle's clock stops with its telemetry.
"""

from __future__ import annotations

from companion.link import AutopilotProfile, VehicleInfo
from companion.runtime.config import EXIT_ABORTED, FlightConfig
from companion.runtime.obedience import Judgement, Verdict
from companion.runtime.phase import Distrust, Phase, Step, Stop, VehicleDisarmed, VehicleLand

TELEMETRY_EXPECTED = frozenset({Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARMING})
"""The phases on the ground that need the control loop's telemetry."""


def lost_link(now_s: float, vehicle: VehicleInfo, config: FlightConfig, airborne: bool) -> Step:
    """No heartbeat for ``config.link_timeout_wall_s``."""
    timeout_s = config.link_timeout_wall_s
    if not now_s - vehicle.last_heartbeat_s > timeout_s:
        return None
    if airborne:
        return VehicleLand("lost link", f"no heartbeat for {timeout_s:g} s")
    return Stop("lost link", "no vehicle heartbeat", EXIT_ABORTED, "aborted: lost link")


def stale_telemetry(
    now_s: float, last_state_wall_s: float, config: FlightConfig, airborne: bool, phase: Phase
) -> Step:
    """No fresh state since ``last_state_wall_s`` for ``config.stale_timeout_wall_s``."""
    timeout_s = config.stale_timeout_wall_s
    if not now_s - last_state_wall_s > timeout_s:
        return None
    if airborne:
        return VehicleLand("stale telemetry", f"no fresh state for {timeout_s:g} s")
    if phase in TELEMETRY_EXPECTED:
        detail = "no ATTITUDE + LOCAL_POSITION_NED"
        return Stop("stale telemetry", detail, EXIT_ABORTED, "aborted: no telemetry")
    return None


def judged(judgement: Judgement, profile: AutopilotProfile) -> Step:
    """What the obedience watch's ``judgement`` of the vehicle means."""
    if judgement.verdict is Verdict.DISTRUST:
        return Distrust(judgement.kind, judgement.detail)
    if judgement.verdict is Verdict.LANDED:
        return VehicleDisarmed(judgement.detail)
    mode = profile.control_mode
    return Stop(
        judgement.kind,
        judgement.detail,
        EXIT_ABORTED,
        f"vehicle left {mode.lower()}",
        action="stop (vehicle in charge)",
    )

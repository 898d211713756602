"""Lock-step pacing of the control loop: in which phases the vehicle's clock stands still,
which received states the loop acts on, and when a setpoint may go out for want of a state.

Pure: each function takes the loop's facts (whether the flight is lock-step, the phase,
what was sent and received) and returns the decision.
"""

from __future__ import annotations

from companion.runtime.phase import Phase
from companion.state import VehicleState

UNSTEPPED = frozenset({Phase.CONFIGURE, Phase.PREFLIGHT})
"""Lock-step: the phases before the stream, in which the vehicle's clock stands still (no
setpoint goes out, states are not taken), so that the configuration's commands meet the
vehicle at time 0 however long their answers take on the wall clock."""


def stepped_states(
    states: list[VehicleState], phase: Phase, lockstep: bool
) -> tuple[list[VehicleState], bool]:
    """The received ``states`` the loop acts on in ``phase`` (none before the stream of a
    lock-step flight: :data:`UNSTEPPED`), and whether what the vehicle said (its reports,
    the commands' answers) is acted on now: lock-step, once the stream runs, only with the
    state of its step, never at a point of the stream that depends on how fast the
    datagrams came."""
    if lockstep and phase in UNSTEPPED:
        return [], True
    return states, not lockstep or bool(states)


def may_kick(lockstep: bool, phase: Phase, sent_any: bool, have_state: bool) -> bool:
    """Whether a setpoint may go out for want of a state (``sent_any``: a setpoint went out
    already; ``have_state``: a state came). A lock-step vehicle's clock stands still before
    the stream (:data:`UNSTEPPED`); the stream's first setpoint, stamped 0 before any
    state, is not sent again, as the vehicle could not tell it from a new step (a stamped
    one sent again is not a step: ``sitl serve``'s retransmission rule), so a late answer
    costs wall time only."""
    if not lockstep:
        return True
    if phase in UNSTEPPED:
        return False
    return not sent_any or have_state

"""Where the flight is: the phases of the flight state machine and the transitions between
them (:data:`TRANSITIONS`, checked by :func:`transition` on every change of phase)."""

from __future__ import annotations

from enum import Enum

from companion.errors import CompanionError


class Phase(Enum):
    """Where the flight is."""

    CONFIGURE = "configure"
    """Before the first command; then setting the message intervals."""
    PREFLIGHT = "preflight"
    """Reading the flight stack's parameters (ArduPilot), before the message intervals."""
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    """Asking for the control mode: OFFBOARD on PX4, GUIDED on ArduCopter."""
    ARMING = "arming"
    TAKEOFF = "takeoff"
    TRAJECTORY = "trajectory"
    HOLD = "hold"
    LANDING = "landing"
    DISARMING = "disarming"
    DONE = "done"


AIRBORNE = frozenset({Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD, Phase.LANDING})

TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    # the flight begins in CONFIGURE: it reads the pre-flight parameters or configures
    Phase.CONFIGURE: frozenset({Phase.PREFLIGHT, Phase.CONFIGURE, Phase.PRESTREAM}),
    Phase.PREFLIGHT: frozenset({Phase.CONFIGURE}),
    Phase.PRESTREAM: frozenset({Phase.OFFBOARD}),
    Phase.OFFBOARD: frozenset({Phase.ARMING}),
    # an interrupt while arming disarms
    Phase.ARMING: frozenset({Phase.TAKEOFF, Phase.DISARMING}),
    # a controller failure holds; the end of a phase, a failsafe or an interrupt lands
    Phase.TAKEOFF: frozenset({Phase.TRAJECTORY, Phase.HOLD, Phase.LANDING}),
    Phase.TRAJECTORY: frozenset({Phase.HOLD, Phase.LANDING}),
    Phase.HOLD: frozenset({Phase.HOLD, Phase.LANDING}),
    Phase.LANDING: frozenset({Phase.HOLD, Phase.DISARMING}),
    Phase.DISARMING: frozenset(),
    Phase.DONE: frozenset(),
}
"""Where each phase may go next, besides DONE (every phase may finish: landed and disarmed,
an abort, a failsafe that leaves the vehicle in charge, an interrupt)."""


class PhaseTransitionError(CompanionError, RuntimeError):
    """A transition the phase machine does not have (a bug, never the vehicle's doing)."""


def transition(current: Phase, to: Phase) -> Phase:
    """The phase after ``current`` when the flight moves to ``to``: ``to`` when
    :data:`TRANSITIONS` has it (or it is DONE), else :class:`PhaseTransitionError`."""
    if to is Phase.DONE or to in TRANSITIONS[current]:
        return to
    raise PhaseTransitionError(f"no transition from {current.value} to {to.value}")

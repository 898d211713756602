"""Where the flight is: the phases of the flight state machine, the transitions between them
(:data:`TRANSITIONS`, checked by :func:`transition` on every change of phase) and the steps
that say what happens next (:data:`Step`), returned by the phases' handlers, the failsafe
policy, the checks of the vehicle, the identification's health and the interrupts, and
applied by the runtime on its one transition path."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from companion.control import Controller, ParameterEstimate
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


# ----- what happens next ------------------------------------------------------------------------


@dataclass(frozen=True)
class Go:
    """Move to ``phase`` (and run its entry)."""

    phase: Phase


@dataclass(frozen=True)
class Land:
    """Descend and land on ``controller`` (None: the landing law)."""

    controller: Controller | None = None


@dataclass(frozen=True)
class Failsafe:
    """A failsafe's ``kind`` and ``detail`` (the report's, the log's and the STATUSTEXT's);
    the subclass says what the flight does about it."""

    kind: str
    detail: str


class Abort(Failsafe):
    """A command the flight needs was refused: abort (land first when airborne)."""


class VehicleLand(Failsafe):
    """The companion cannot finish the flight itself: ask the vehicle to land, then stop."""


@dataclass(frozen=True)
class Stop(Failsafe):
    """Stop the flight where it is: the failsafe event (``kind``, ``detail``, ``action``),
    then the end with exit ``code`` and ``outcome`` (a refusal before arming, a lost link
    on the ground, a vehicle that took charge)."""

    code: int
    outcome: str
    action: str = "abort"


class Distrust(Failsafe):
    """The vehicle does not obey or its telemetry is implausible: never fly on it."""


@dataclass(frozen=True)
class NominalHold(Failsafe):
    """The flight law or its identifier failed: identification stops, the nominal law flies,
    holds, then lands. ``identified``: the estimate to keep (the last one of an identifier
    that froze itself), None to keep the one taken before."""

    identified: ParameterEstimate | None = None
    action: str = "identification stopped; nominal parameters; hold then land"


@dataclass(frozen=True)
class InterruptLand(Failsafe):
    """The first interrupt in the air: land and disarm on the landing law (said on stderr, in
    the report and the log; no STATUSTEXT, nothing failed on the vehicle)."""

    action: str = "land and disarm"


@dataclass(frozen=True)
class Disarm:
    """Disarm now, without waiting for a touch-down (an interrupt while arming: the arm may
    already be accepted)."""


@dataclass(frozen=True)
class Finish:
    """End the flight with exit ``code`` and ``outcome``, no failsafe event (an interrupt on
    the ground)."""

    code: int
    outcome: str


@dataclass(frozen=True)
class VehicleDisarmed:
    """The vehicle disarmed itself on the ground in the landing: the flight is over."""

    detail: str


@dataclass(frozen=True)
class Disarmed:
    """The vehicle acknowledged the disarm after touch-down: the flight is over."""


Step = (
    Go | Land | Abort | VehicleLand | Stop | Distrust | NominalHold | InterruptLand | Disarm
    | Finish | Disarmed | VehicleDisarmed | None
)  # fmt: skip
"""What happens next (None: stay), as a phase's handler, a failsafe, a check, the
identification's health or an interrupt says."""

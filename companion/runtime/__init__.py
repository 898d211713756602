"""The flight state machine of ``companion fly``: the shell around the controllers.

Connect, wait for the vehicle, check that its flight stack can fly this output (the
:class:`~companion.link.AutopilotProfile` of its HEARTBEAT.autopilot: PX4 or ArduCopter; on
ArduPilot, pre-flight parameter reads), set message intervals, stream setpoints, ask for the
companion's control mode (MAV_CMD_DO_SET_MODE: PX4 OFFBOARD, custom main mode 6; ArduCopter
GUIDED, custom mode 4), arm, take off (a smooth transition to the
trajectory's start: off the ground on the nominal non-adaptive controller so the identifier
never sees ground contact, then, once clear of it, on the flight law, which identifies during
the climb), fly the trajectory (the chosen, possibly adaptive, controller), land
(a descent flown on the last healthy belief), disarm.

The control loop is driven by the vehicle's clock: every fresh pair of ATTITUDE and
LOCAL_POSITION_NED is offered to a :class:`~companion.scheduler.DeadlineScheduler` at the
control rate, and a due tick computes and sends one setpoint. Against a lock-step simulator
(which advances one period per setpoint) the loop therefore runs as fast as both sides can;
against a real-time vehicle at its pace, with late ticks counted as overruns.

Failsafes (each reported on stderr, in the log's ``event`` column, as a STATUSTEXT on the
link, and in the report):

- stale telemetry or a lost link while flying: the companion cannot control, so it asks the
  vehicle to land (PX4: MAV_CMD_NAV_LAND; ArduCopter: LAND mode) and stops;
- the vehicle leaves the control mode (OFFBOARD, GUIDED) while flying: it is in charge, the
  companion stops;
- a NaN estimate or output, or an identifier that froze itself (ParameterEstimate.healthy
  False): identification stops, the nominal non-adaptive controller takes over, holds the
  position, then lands and disarms;
- SIGINT/SIGTERM: land and disarm (a second one asks the vehicle to land and stops);
- a refused or unanswered command: the flight is aborted (landing first when airborne);
- an output the flight stack cannot take, or an ArduPilot parameter that would make the
  setpoints mean something else (GUID_OPTIONS bit 3 clear, or unread): refused before
  anything is armed.

On the attitude path the companion identifies from the stack's report of its mixer's
outputs when they come fast enough (:mod:`.motor_feed`); otherwise the mass only.

The package, one concept per module: :mod:`.flight` (:class:`FlightRuntime`, the
coordinator of the phase machine), :mod:`.handshake` (the requests to the vehicle),
:mod:`.config`, :mod:`.phase` (the phases and their transitions), :mod:`.ground` (the
phases on the ground: their commands, each answer's next step as a value), :mod:`.airborne`
(the phases in the air: their references and ends), :mod:`.failsafes` (the failsafe policy
as steps), :mod:`.interrupts` (the interrupt count and its step per phase),
:mod:`.vehicle_checks` (each check of the vehicle's telemetry, obedience and link as a
failsafe step), :mod:`.identification_health` (the identification to the ground station, the
identification failsafe as a step), :mod:`.references` (:class:`Brake`, the landing descent,
the follower), :mod:`.obedience` (the failsafe policy on what the vehicle reports),
:mod:`.setpoints` (output encoding), :mod:`.motor_feed` (the attitude path's motor
outputs), :mod:`.laws` (which control law flies, phase by phase), :mod:`.finite`,
:mod:`.profiling` and :mod:`.report`.
"""

from __future__ import annotations

from companion.runtime.airborne import (
    LANDED_ALTITUDE_M,
    LANDED_CONFIRM_S,
    LANDED_SPEED_M_S,
    AirbornePhases,
)
from companion.runtime.config import (
    DEFAULT_GATE,
    EXIT_ABORTED,
    EXIT_FAILSAFE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNTRUSTED,
    MOTOR_OUTPUTS_AUTO,
    MOTOR_OUTPUTS_CHOICES,
    MOTOR_OUTPUTS_OFF,
    MOTOR_OUTPUTS_PWM,
    MOTOR_OUTPUTS_RPM,
    OUTPUT_ATTITUDE,
    OUTPUT_MOTORS,
    SLOW_TELEMETRY_HZ,
    FlightConfig,
    RuntimeConfigError,
)
from companion.runtime.finite import (
    estimate_is_finite,
    output_is_finite,
)
from companion.runtime.flight import (
    MAX_WAIT_S,
    MS_PER_S,
    FlightRuntime,
)
from companion.runtime.ground import (
    DISARM_ATTEMPTS,
    DISARM_RETRY_S,
    DISARM_SPOOL_DOWN_S,
    DISARM_WAIT_LANDED_S,
    GroundPhases,
)
from companion.runtime.handshake import (
    TELEMETRY_CONTROL,
    TELEMETRY_SLOW,
)
from companion.runtime.laws import ControllerFactory, FlightLaws
from companion.runtime.motor_feed import (
    FAST_MOTOR_OUTPUT_RATE_HZ,
    MIN_MOTOR_OUTPUT_RATE_HZ,
    MOTOR_OUTPUT_STALE_S,
    AppliedControllerFactory,
    choose_motor_outputs,
)
from companion.runtime.phase import (
    AIRBORNE,
    TRANSITIONS,
    Phase,
    PhaseTransitionError,
    transition,
)
from companion.runtime.references import (
    Brake,
)
from companion.runtime.report import (
    NO_P_DIAGONAL,
    FailsafeEvent,
    FlightReport,
    body_json,
)
from companion.runtime.setpoints import (
    NO_MOTOR_COMMANDS,
)

__all__ = [
    "AIRBORNE",
    "DEFAULT_GATE",
    "DISARM_ATTEMPTS",
    "DISARM_RETRY_S",
    "DISARM_SPOOL_DOWN_S",
    "DISARM_WAIT_LANDED_S",
    "EXIT_ABORTED",
    "EXIT_FAILSAFE",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_UNTRUSTED",
    "FAST_MOTOR_OUTPUT_RATE_HZ",
    "LANDED_ALTITUDE_M",
    "LANDED_CONFIRM_S",
    "LANDED_SPEED_M_S",
    "MAX_WAIT_S",
    "MIN_MOTOR_OUTPUT_RATE_HZ",
    "MOTOR_OUTPUTS_AUTO",
    "MOTOR_OUTPUTS_CHOICES",
    "MOTOR_OUTPUTS_OFF",
    "MOTOR_OUTPUTS_PWM",
    "MOTOR_OUTPUTS_RPM",
    "MOTOR_OUTPUT_STALE_S",
    "MS_PER_S",
    "NO_MOTOR_COMMANDS",
    "NO_P_DIAGONAL",
    "OUTPUT_ATTITUDE",
    "OUTPUT_MOTORS",
    "SLOW_TELEMETRY_HZ",
    "TELEMETRY_CONTROL",
    "TELEMETRY_SLOW",
    "TRANSITIONS",
    "AirbornePhases",
    "AppliedControllerFactory",
    "Brake",
    "ControllerFactory",
    "FailsafeEvent",
    "FlightConfig",
    "FlightLaws",
    "FlightReport",
    "FlightRuntime",
    "GroundPhases",
    "Phase",
    "PhaseTransitionError",
    "RuntimeConfigError",
    "body_json",
    "choose_motor_outputs",
    "estimate_is_finite",
    "output_is_finite",
    "transition",
]

"""The phases on the ground: the commands before take-off and after touch-down.

Before take-off the flight reads the stack's pre-flight parameters (PREFLIGHT, ArduPilot
only), asks for the message intervals (CONFIGURE), streams setpoints (PRESTREAM, in the
runtime's tick), asks for the control mode (OFFBOARD: PX4 OFFBOARD, ArduCopter GUIDED) and
arms (ARMING); after touch-down it disarms (DISARMING), retrying while the vehicle's land
detector has not caught up. :class:`GroundPhases` keeps the command or parameter read in
flight and, per phase, one small handler of its answer. A handler does not change the phase
itself: it returns what happens next as a value (a :data:`companion.runtime.phase.Step`:
``Go``, ``Abort``, ``Stop``, ``Disarmed``, or None to wait), and the runtime applies it on
its one transition path (:meth:`companion.runtime.flight.FlightRuntime._apply`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from companion.link import (
    PX4_PROFILE,
    AutopilotProfile,
    CommandError,
    PendingCommand,
    PendingParam,
    VehicleInfo,
    autopilot_name,
    mavlink,
    motor_output_refusal,
    preflight_verdict,
    resolve_autopilot,
)
from companion.runtime.config import EXIT_ABORTED, OUTPUT_MOTORS, FlightConfig
from companion.runtime.handshake import Commander, IntervalRequest, message_intervals
from companion.runtime.phase import Abort, Disarmed, Go, Phase, Step, Stop
from companion.runtime.report import FlightReport

DISARM_SPOOL_DOWN_S = 0.3
DISARM_WAIT_LANDED_S = 3.0
DISARM_RETRY_S = 0.5
DISARM_ATTEMPTS = 4


class GroundPhases:
    """The ground phases' commands (see the module docstring)."""

    def __init__(
        self,
        commander: Commander,
        config: FlightConfig,
        report: FlightReport,
        say: Callable[[str], None],
    ) -> None:
        self.commander = commander
        self.config = config
        self.report = report
        self._say = say
        self.profile: AutopilotProfile = PX4_PROFILE
        """The flight stack's profile; resolved from the vehicle's heartbeat."""
        self.pending: PendingCommand | None = None
        """The command in flight, if any."""
        self._config_queue: list[IntervalRequest] = []
        self._preflight_queue: list[str] = []
        self._param_read: PendingParam | None = None
        self.arm_accepted = False
        self.disarm_at_s = math.inf
        self.touchdown_s = math.inf
        self.disarm_attempts = 0
        # each phase's handler of the command it sent, once answered (None: not sent yet)
        self._answered: dict[Phase, Callable[[PendingCommand | None], Step]] = {
            Phase.CONFIGURE: self._configure_answered,
            Phase.OFFBOARD: self._offboard_answered,
            Phase.ARMING: self._arming_answered,
            Phase.DISARMING: self._disarming_answered,
        }

    # ----- before the first command ----------------------------------------------------------

    def choose_profile(self, heartbeat_autopilot: int) -> Step:
        """Take the flight stack's profile; a :class:`~companion.runtime.phase.Stop` when it
        cannot fly the chosen output."""
        self.profile = resolve_autopilot(heartbeat_autopilot, self.config.autopilot)
        self.report.extra["autopilot"] = self.profile.name
        detected = resolve_autopilot(heartbeat_autopilot)
        self._say(
            f"autopilot {autopilot_name(heartbeat_autopilot)}: flying it as "
            f"{self.profile.name} ({self.profile.control_mode})"
        )
        if detected is not self.profile:
            self._say(
                f"warning: the heartbeat says {detected.name}; flying it as {self.profile.name} "
                f"as asked, although {self.profile.control_mode}'s mode number may mean another "
                f"mode on {detected.name}"
            )
        if self.config.output == OUTPUT_MOTORS:
            refusal = motor_output_refusal(self.profile)
            if refusal is not None:
                return Stop("unsupported output", refusal, EXIT_ABORTED, f"refused: {refusal}")
        return None

    def start(self) -> Step:
        """Read the stack's pre-flight parameters (none on PX4), then configure."""
        self._preflight_queue = list(self.profile.preflight_params)
        return Go(Phase.PREFLIGHT if self._preflight_queue else Phase.CONFIGURE)

    def configure(self, motor_outputs: bool) -> None:
        """CONFIGURE's entry: the message intervals to ask for (``motor_outputs``: the
        stack's motor-output reports too)."""
        self._config_queue = message_intervals(self.config, self.profile, motor_outputs)

    def enter_arming(self) -> None:
        """ARMING's entry: the arm command."""
        self.pending = self.commander.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))

    def enter_disarming(self, disarm_at_s: float, touchdown_s: float) -> None:
        """DISARMING's entry: disarm from ``disarm_at_s`` (vehicle time, s) once the vehicle
        says it landed or :data:`DISARM_WAIT_LANDED_S` after ``touchdown_s``."""
        self.disarm_at_s = disarm_at_s
        self.touchdown_s = touchdown_s

    # ----- the answers -------------------------------------------------------------------------

    def advance(self, phase: Phase, last_t_s: float | None) -> Step:
        """What the command (or parameter read) of ``phase`` came back with, once it did;
        ``last_t_s`` is the newest state's time (s)."""
        if phase is Phase.PREFLIGHT:
            return self._preflight_answered()
        pending = self.pending
        if pending is not None and pending.pending:
            return None
        if pending is not None and pending.error is not None:
            self.pending = None
            return self._command_error(phase, pending.error, last_t_s)
        self.pending = None
        answered = self._answered.get(phase)
        return None if answered is None else answered(pending)

    def _preflight_answered(self) -> Step:
        """Judge the parameter read that came back, then read the next one or configure."""
        read = self._param_read
        if read is not None and read.pending:
            return None
        if read is not None:
            self._param_read = None
            name = self._preflight_queue.pop(0)
            verdict = preflight_verdict(name, read.value, read.waited_s)
            if not verdict.ok:
                message = verdict.message
                return Stop("preflight refused", message, EXIT_ABORTED, f"refused: {message}")
            if verdict.message:
                self._say(f"warning: {verdict.message}")
                self.report.extra.setdefault("warnings", []).append(verdict.message)
            else:
                self._say(f"{name} = {read.value:g}: ok")
        if self._preflight_queue:
            self._param_read = self.commander.read_param(self._preflight_queue[0])
            return None
        return Go(Phase.CONFIGURE)

    def _configure_answered(self, pending: PendingCommand | None) -> Step:
        if pending is not None:
            self._config_queue.pop(0)
        if self._config_queue:
            self.pending = self.commander.interval(self._config_queue[0])
            return None
        return Go(Phase.PRESTREAM)

    def _offboard_answered(self, pending: PendingCommand | None) -> Step:
        if pending is None:
            self.pending = self.commander.command(
                mavlink.MAV_CMD_DO_SET_MODE, self.profile.control_mode_params
            )
            return None
        self._say(f"vehicle accepted {self.profile.control_mode}")
        return Go(Phase.ARMING)

    def _arming_answered(self, pending: PendingCommand | None) -> Step:
        if pending is not None:
            self.arm_accepted = True
        return None

    def _disarming_answered(self, pending: PendingCommand | None) -> Step:
        if pending is not None and pending.params[0] == 0:
            return Disarmed()
        return None

    def _command_error(self, phase: Phase, error: CommandError, last_t_s: float | None) -> Step:
        if phase is Phase.CONFIGURE:
            request = self._config_queue.pop(0)
            self._say(f"message interval for {request.name} not set: {error}")
            if request.essential:
                return Abort("command refused", str(error))
            return self.advance(phase, last_t_s)
        if phase is Phase.DISARMING and self.disarm_attempts < DISARM_ATTEMPTS:
            # The vehicle's land detector may need a moment longer than ours.
            self._say(f"{error}; retrying")
            assert last_t_s is not None
            self.disarm_at_s = last_t_s + DISARM_RETRY_S
            return None
        return Abort("command refused", str(error))

    # ----- DISARMING's tick ---------------------------------------------------------------------

    def disarm_when_landed(self, t_s: float, vehicle: VehicleInfo | None) -> None:
        """At a tick of DISARMING with no command out: send the disarm once it is due and the
        vehicle says it landed (or does not say, or the wait is over)."""
        landed = vehicle is None or vehicle.landed_state in (
            mavlink.MAV_LANDED_STATE_UNDEFINED,  # the vehicle does not say: trust ours
            mavlink.MAV_LANDED_STATE_ON_GROUND,
        )
        waited = t_s - self.touchdown_s >= DISARM_WAIT_LANDED_S
        if t_s >= self.disarm_at_s and (landed or waited):
            self.disarm_attempts += 1
            self.pending = self.commander.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,))

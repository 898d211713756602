"""The flight runtime: the coordinator that flies one flight over a link."""

from __future__ import annotations

import contextlib
import gc
import math
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from companion.connect_url import waiting_text
from companion.control import (
    Controller,
    ControlOutput,
    ParameterEstimate,
    Trajectory,
    TrajectoryPoint,
)
from companion.flightlog import FlightLog
from companion.gcs_stream import EventWatch, IdentifierReport, StreamSchedule, named_values
from companion.link import (
    PX4_PROFILE,
    AutopilotProfile,
    CommandError,
    Link,
    LinkError,
    PendingCommand,
    PendingParam,
    autopilot_name,
    mavlink,
    motor_output_refusal,
    preflight_verdict,
    resolve_autopilot,
)
from companion.runtime.config import (
    EXIT_ABORTED,
    EXIT_FAILSAFE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNTRUSTED,
    OUTPUT_MOTORS,
    FlightConfig,
)
from companion.runtime.finite import estimate_is_finite
from companion.runtime.handshake import Commander, IntervalRequest, message_intervals
from companion.runtime.laws import ControllerFactory, FlightLaws
from companion.runtime.motor_feed import (
    AppliedControllerFactory,
    MotorOutputFeed,
)
from companion.runtime.obedience import ObedienceWatch, Verdict, disobedience
from companion.runtime.phase import AIRBORNE, Phase, transition
from companion.runtime.profiling import TickProfile
from companion.runtime.references import (
    Brake,
    ReferenceFollower,
    at_rest,
    landing_descent,
    yaw_shifted,
)
from companion.runtime.report import FailsafeEvent, FlightReport, TrackingStats, table_row_line
from companion.runtime.setpoints import SetpointSender
from companion.scheduler import DeadlineScheduler
from companion.state import VehicleState
from companion.takeoff import Takeoff
from companion.telemetry_gate import FollowMonitor, TelemetryGate
from companion.vehicle import Vehicle

LANDED_ALTITUDE_M = 0.08
LANDED_SPEED_M_S = 0.15
LANDED_CONFIRM_S = 0.3
DISARM_SPOOL_DOWN_S = 0.3
DISARM_WAIT_LANDED_S = 3.0
DISARM_RETRY_S = 0.5
DISARM_ATTEMPTS = 4
MAX_WAIT_S = 0.01
MS_PER_S = 1000.0


# ----- the runtime -------------------------------------------------------------------------


class FlightRuntime:
    """Flies one flight over a :class:`~companion.link.Link` (see the module docstring)."""

    def __init__(
        self,
        link: Link,
        nominal: Vehicle,
        trajectory: Trajectory,
        controller_factory: ControllerFactory,
        config: FlightConfig | None = None,
        *,
        log: FlightLog | None = None,
        err: TextIO | None = None,
        wall_clock: Callable[[], float] = time.monotonic,
        applied_factory: AppliedControllerFactory | None = None,
    ) -> None:
        """Set up a flight; nothing is sent before :meth:`run`. ``applied_factory`` builds
        the flight law that identifies from the vehicle's motor outputs (attitude path;
        without it the attitude path identifies the mass only)."""
        self.link = link
        self.nominal = nominal
        self.trajectory = trajectory
        self.config = config or FlightConfig()
        self.log = log
        self.err = sys.stderr if err is None else err
        self.clock = wall_clock
        self.report = FlightReport()
        self.phase = Phase.CONFIGURE
        self._airborne = False
        period_ms = MS_PER_S / self.config.rate_hz
        # Prefetching needs the period in whole milliseconds (the telemetry's resolution).
        whole_ms = abs(period_ms - round(period_ms)) < 1e-9
        self.references = ReferenceFollower(round(period_ms) if whole_ms else None)
        self._scheduler = DeadlineScheduler(1.0 / self.config.rate_hz)
        self._last_state: VehicleState | None = None
        self._last_state_wall = -math.inf
        self._pending: PendingCommand | None = None
        self._config_queue: list[IntervalRequest] = []
        self.commander = Commander(link, self.config)
        self.profile: AutopilotProfile = PX4_PROFILE
        """The flight stack's profile; resolved from the vehicle's heartbeat in :meth:`run`."""
        self._preflight_queue: list[str] = []
        self._param_read: PendingParam | None = None
        self._phase_start_s: float | None = None
        self._ground: VehicleState | None = None
        self._takeoff: Takeoff | None = None
        self._yaw_shift_rad = 0.0
        self._landed_since: float | None = None
        self._interrupts = 0
        self._handled_interrupts = 0
        self._pending_event = ""
        self._gcs_schedule = StreamSchedule()
        self._gcs_events = EventWatch()
        self.tracking = TrackingStats()
        self.profiling = TickProfile()
        self._failsafe_land_sent = False
        self._disarm_at_s = math.inf
        self._touchdown_s = math.inf
        self._disarm_attempts = 0
        self._arm_accepted = False
        self._freeze_gc = False
        self._gate = TelemetryGate(self.config.gate)
        follow = FollowMonitor()
        self.setpoints = SetpointSender(link, nominal, self.config, follow, wall_clock)
        self.obedience = ObedienceWatch(nominal, follow, self.config.output == OUTPUT_MOTORS)
        self.motor_feed = MotorOutputFeed(nominal, self.config, applied_factory, self._say)
        self.laws = FlightLaws(nominal, controller_factory, self.config.adaptive, self.motor_feed)

    # ----- reporting ---------------------------------------------------------------------

    def _say(self, text: str) -> None:
        print(f"companion: {text}", file=self.err, flush=True)

    def _event(self, kind: str, detail: str, action: str) -> None:
        t = None if self._last_state is None else self._last_state.t_s
        self.report.failsafes.append(FailsafeEvent(t, kind, detail, action))
        self._say(f"FAILSAFE {kind}: {detail} -> {action}")
        self._pending_event = f"{kind}: {action}"
        self.link.send_statustext(f"companion {kind}: {action}")

    def _set_phase(self, phase: Phase) -> None:
        self.phase = transition(self.phase, phase)
        # Enum members hash in Python: the loop asks this every period, so keep the answer.
        self._airborne = phase in AIRBORNE
        self._phase_start_s = None if self._last_state is None else self._last_state.t_s
        if phase is Phase.PRESTREAM:
            # Telemetry is judged stale from here on, not from the (slow) configuration.
            self._last_state_wall = self.clock()
        if phase is not Phase.DONE:
            self.report.phase_reached = phase.value

    # ----- signals -----------------------------------------------------------------------

    def interrupt(self) -> None:
        """Ask the flight to land and disarm (a second call: ask the vehicle to land)."""
        self._interrupts += 1

    def _install_signals(self) -> dict[int, Any]:
        previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread
                previous[sig] = signal.signal(sig, lambda _s, _f: self.interrupt())
        return previous

    # ----- references ----------------------------------------------------------------------

    def _start_takeoff(self, state: VehicleState) -> None:
        cfg = self.config
        takeoff = Takeoff.plan(
            state.pos_nwu_m, float(state.euler_rad[2]), self.trajectory.sample(0.0),
            cfg.takeoff_speed_m_s, cfg.takeoff_min_s, cfg.settle_s,
        )  # fmt: skip
        self._takeoff = takeoff
        self._ground = state
        self._yaw_shift_rad = takeoff.yaw_shift_rad
        self.references.follow(takeoff.sample, state.t_s, takeoff.duration_s)
        self.laws.start_takeoff()
        self._set_phase(Phase.TAKEOFF)
        end = np.round(takeoff.climb.end_nwu_m, 2)
        self._say(f"armed; taking off to {end} (NWU) in {takeoff.climb.duration_s:.1f} s")

    def _start_trajectory(self, t_s: float) -> None:
        fn = yaw_shifted(self.trajectory, self._yaw_shift_rad)
        self.references.follow(fn, t_s, float(self.trajectory.duration_s))
        self.laws.start_trajectory()
        self._set_phase(Phase.TRAJECTORY)
        self._say("flying the trajectory")

    # ----- motor outputs (the attitude path's identification) --------------------------------

    def _current_ref_point(self, t_s: float) -> TrajectoryPoint:
        if self.references.fn is not None:
            return self.references.at(t_s)
        assert self._last_state is not None
        return at_rest(self._last_state)

    def _start_hold(self, t_s: float) -> None:
        brake = Brake(self._current_ref_point(t_s), self.config.brake_s)
        self.references.follow(brake.sample, t_s, self.config.brake_s + self.config.hold_s)
        self._set_phase(Phase.HOLD)

    def _start_landing(self, t_s: float, controller: Controller | None = None) -> None:
        if self._ground is None:
            return
        cfg = self.config
        ground_z = float(self._ground.pos_nwu_m[2]) - cfg.land_below_ground_m
        fn, duration = landing_descent(
            self._current_ref_point(t_s), ground_z, cfg.brake_s, cfg.descent_speed_m_s
        )
        self.references.follow(fn, t_s, duration)
        self.laws.current = controller or self.laws.landing_law()
        self._landed_since = None
        self._set_phase(Phase.LANDING)
        self._say("landing")

    # ----- commands ------------------------------------------------------------------------

    def _command(self, command: int, params: tuple[float, ...]) -> PendingCommand:
        return self.commander.command(command, params)

    def _abort(self, kind: str, detail: str) -> None:
        airborne = self.phase in AIRBORNE
        if airborne and self.phase is not Phase.LANDING and self._last_state is not None:
            self._event(kind, detail, "landing")
            self._start_landing(self._last_state.t_s, self.laws.nominal_law())
            self.report.exit_code = EXIT_ABORTED
            return
        self._event(kind, detail, "abort")
        self._finish(EXIT_ABORTED, f"aborted: {detail}")

    def _finish(self, code: int, outcome: str) -> None:
        if self.report.exit_code == EXIT_OK or code != EXIT_OK:
            self.report.exit_code = max(self.report.exit_code, code)
        self.report.outcome = outcome
        self._set_phase(Phase.DONE)

    def _vehicle_land(self, kind: str, detail: str, code: int = EXIT_ABORTED) -> None:
        """We cannot control: ask the vehicle to land by itself, then stop (exit ``code``)."""
        profile = self.profile
        self._event(kind, detail, f"vehicle asked to land ({profile.land_action})")
        if not self._failsafe_land_sent:
            self._failsafe_land_sent = True
            pending = self._command(profile.land_command, profile.land_params)
            while pending.pending:
                self.link.drain(0.01)
                self.link.service()
            if pending.error is not None:
                self._say(f"the vehicle did not accept {profile.land_action}: {pending.error}")
        self._finish(code, f"failsafe: {detail}")

    def _distrust(self, kind: str, detail: str) -> None:
        """The vehicle does not obey or its telemetry is implausible: never fly on it.

        Airborne (or disarming): ask the vehicle to land by itself and stop; before take-off:
        abort. Whatever the identifier saw since is not trusted either."""
        if self.laws.identified is not None or self.laws.flight is not None:
            self.report.extra["identifier_healthy"] = False
            self.report.extra["identification_trusted"] = False
        if self._airborne or self.phase is Phase.DISARMING:
            self._vehicle_land(kind, detail, EXIT_UNTRUSTED)
            return
        self._event(kind, detail, "abort")
        self._finish(EXIT_UNTRUSTED, f"aborted: {detail}")

    def _believe(self, states: list[VehicleState], now: float) -> bool:
        """Pass fresh states through the plausibility gate; False (after the failsafe) when one
        fails."""
        gate = self._gate
        for state in states:
            verdict = gate.check(state, now)
            if not verdict.ok:
                self._distrust("implausible telemetry", verdict.reason)
                return False
        return True

    def _check_obeys(self, state: VehicleState, ref: TrajectoryPoint) -> bool:
        """Airborne: the vehicle is where the commands take it; False after the failsafe
        when it is not (:func:`~companion.runtime.obedience.disobedience`)."""
        cfg = self.config
        judgement = disobedience(state, ref, cfg.max_tilt_rad, cfg.max_tracking_error_m)
        if judgement is None:
            return True
        self._distrust(judgement.kind, judgement.detail)
        return False

    def _advance_commands(self) -> None:
        if self.phase is Phase.PREFLIGHT:
            self._advance_preflight()
            return
        pending = self._pending
        if pending is not None and pending.pending:
            return
        if pending is not None and pending.error is not None:
            self._pending = None
            self._on_command_error(pending.error)
            return
        self._pending = None
        if self.phase is Phase.CONFIGURE:
            if pending is not None:
                self._config_queue.pop(0)
            if self._config_queue:
                self._pending = self.commander.interval(self._config_queue[0])
            else:
                self._set_phase(Phase.PRESTREAM)
        elif self.phase is Phase.OFFBOARD:
            if pending is None:
                self._pending = self._command(
                    mavlink.MAV_CMD_DO_SET_MODE, self.profile.control_mode_params
                )
            else:
                self._say(f"vehicle accepted {self.profile.control_mode}")
                self._set_phase(Phase.ARMING)
                self._pending = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
        elif self.phase is Phase.ARMING and pending is not None:
            self._arm_accepted = True
        elif self.phase is Phase.DISARMING and pending is not None and pending.params[0] == 0:
            code = EXIT_OK if not self.report.failsafes else EXIT_FAILSAFE
            if self._interrupts:
                code = EXIT_INTERRUPTED
            self._say("landed and disarmed")
            self._finish(code, "landed and disarmed")

    def _advance_preflight(self) -> None:
        """Judge the parameter read that came back, then read the next one or configure."""
        read = self._param_read
        if read is not None and read.pending:
            return
        if read is not None:
            self._param_read = None
            name = self._preflight_queue.pop(0)
            verdict = preflight_verdict(name, read.value, read.waited_s)
            if not verdict.ok:
                self._event("preflight refused", verdict.message, "abort")
                self._finish(EXIT_ABORTED, f"refused: {verdict.message}")
                return
            if verdict.message:
                self._say(f"warning: {verdict.message}")
                self.report.extra.setdefault("warnings", []).append(verdict.message)
            else:
                self._say(f"{name} = {read.value:g}: ok")
        if self._preflight_queue:
            self._param_read = self.commander.read_param(self._preflight_queue[0])
            return
        self._configure()

    def _on_command_error(self, error: CommandError) -> None:
        if self.phase is Phase.CONFIGURE:
            request = self._config_queue.pop(0)
            self._say(f"message interval for {request.name} not set: {error}")
            if request.essential:
                self._abort("command refused", str(error))
                return
            self._advance_commands()
            return
        if self.phase is Phase.DISARMING and self._disarm_attempts < DISARM_ATTEMPTS:
            # The vehicle's land detector may need a moment longer than ours.
            self._say(f"{error}; retrying")
            assert self._last_state is not None
            self._disarm_at_s = self._last_state.t_s + DISARM_RETRY_S
            return
        self._abort("command refused", str(error))

    # ----- setpoints -----------------------------------------------------------------------

    # ----- the control tick ----------------------------------------------------------------

    def _tick(self, state: VehicleState, wall0: float) -> None:
        """One control tick on a fresh ``state`` noticed at ``wall0`` (the wall clock)."""
        t = state.t_s
        self.profiling.tick(t, wall0)
        self.report.ticks += 1
        if self.log is not None:
            self.log.vehicle_time(t)
        if not self._airborne:
            self.setpoints.idle(state)
            self._idle_transitions(state)
            return
        if self.phase is Phase.TAKEOFF and t >= self.references.end_s:
            self._start_trajectory(t)
        elif (
            self.phase is Phase.TAKEOFF
            and self.laws.flight is None
            and self._takeoff is not None
            and self._takeoff.flight_law_takes_over(t - self.references.t0_s, state.pos_nwu_m)
        ):
            self.laws.start_flight_law()
        elif self.phase is Phase.TRAJECTORY and t >= self.references.end_s:
            self.laws.identified = self.laws.estimate()
            self._start_landing(t)
        elif self.phase is Phase.HOLD and t >= self.references.end_s:
            self._start_landing(t, self.laws.current)
        ref = self.references.at(t)
        if not self._check_obeys(state, ref):
            return
        laws = self.laws
        controller = laws.current
        assert controller is not None
        clock = self.clock
        law0 = clock()
        if self.motor_feed.aligner is not None and laws.feed_motor_outputs(controller, t):
            self.report.extra.setdefault("warnings", []).append("motor outputs stopped")
        step = laws.control(controller, state, ref)
        law_us = (clock() - law0) * 1e6
        if step is None or not estimate_is_finite(step[1]) or not step[1].healthy:
            if not self._identification_failsafe(state, step):
                return
            controller = laws.current
            assert controller is not None
            ref = self.references.at(t)
            step = laws.control(controller, state, ref)
            if step is None:
                self._vehicle_land("controller failure", "the nominal controller failed too")
                return
        out, est = step
        setpoints = self.setpoints
        cmds, thrust_norm = setpoints.output(out)
        self.motor_feed.sent(state, out)
        self.profiling.sent(
            wall0, setpoints.presend_wall_s, setpoints.last_wall_s, law_us,
            self.link.last_datagram_s,
        )  # fmt: skip
        if self.phase is Phase.TRAJECTORY:
            self.tracking.add(state, ref, out)
            if controller is laws.flight:
                laws.identified = est
        if self.log is not None:
            self._log_row(state, ref, out, cmds, thrust_norm, est)
        if controller is laws.flight and self._gcs_schedule.due(t):
            self._report_identification(t, controller)
        if self.phase is Phase.LANDING:
            self._check_landed(state)
        if self._airborne:
            self.references.prefetch(t)

    def _report_identification(self, t_s: float, controller: Controller) -> None:
        """The identifier's estimate, confidence and health to the ground station
        (:mod:`companion.gcs_stream`); nothing for a controller without an identifier."""
        ident = controller.identifier
        if ident is None:
            return
        est = ident.estimate()
        report = IdentifierReport(
            mass_kg=est.mass_kg,
            inertia_kg_m2=est.inertia_kg_m2,
            relative_std=ident.relative_std().tolist(),
            healthy=bool(ident.healthy),
            iterations=int(ident.iterations),
            rejected=int(ident.rejected),
            reason=str(ident.reason),
        )
        self.link.send_named_values(round(t_s * 1000.0), named_values(report))
        for text in self._gcs_events.texts(report, t_s):
            self._say(text)
            self.link.send_statustext(text, mavlink.MAV_SEVERITY_INFO)

    def _identification_failsafe(
        self, state: VehicleState, step: tuple[ControlOutput, ParameterEstimate] | None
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

    def _log_row(
        self,
        state: VehicleState,
        ref: TrajectoryPoint,
        out: ControlOutput,
        cmds: list[float],
        thrust_norm: float,
        est: ParameterEstimate,
    ) -> None:
        if self.log is None:
            return
        line = table_row_line(
            state, ref, out, cmds, thrust_norm, est, self.phase.value, self._pending_event
        )
        self.log.row_line(line, self.setpoints.last_wall_s)
        self._pending_event = ""

    def _check_landed(self, state: VehicleState) -> None:
        assert self._ground is not None
        cfg = self.config
        t = state.t_s
        vehicle = self.link.vehicle
        on_ground = vehicle is not None and (
            vehicle.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        )
        low = abs(state.pos_nwu_m[2] - self._ground.pos_nwu_m[2]) < LANDED_ALTITUDE_M
        slow = float(np.linalg.norm(state.vel_nwu_m_s)) < LANDED_SPEED_M_S
        descended = t >= self.references.end_s - 0.25 * (
            self.references.end_s - self.references.t0_s
        )
        if descended and (on_ground or (low and slow)):
            if self._landed_since is None:
                self._landed_since = t
            if t - self._landed_since >= LANDED_CONFIRM_S:
                self._say("touched down; motors to idle, disarming")
                self._set_phase(Phase.DISARMING)
                self._disarm_at_s = t + DISARM_SPOOL_DOWN_S
                self._touchdown_s = t
        else:
            self._landed_since = None
        if t > self.references.end_s + cfg.land_timeout_s and self.phase is Phase.LANDING:
            self._vehicle_land("landing timeout", "no touchdown detected")

    def _idle_transitions(self, state: VehicleState) -> None:
        if self.phase is Phase.PRESTREAM:
            if self._phase_start_s is None:
                self._phase_start_s = state.t_s
            if state.t_s - self._phase_start_s >= self.config.prestream_s:
                if self.motor_feed.watching:
                    flight = self.motor_feed.decide()
                    if flight is not None:
                        self.laws.prebuilt_flight_law(flight)
                self._set_phase(Phase.OFFBOARD)
                self._advance_commands()
        elif self.phase is Phase.ARMING and self._arm_accepted:
            self._start_takeoff(state)
        elif self.phase is Phase.DISARMING and self._pending is None:
            vehicle = self.link.vehicle
            landed = vehicle is None or vehicle.landed_state in (
                mavlink.MAV_LANDED_STATE_UNDEFINED,  # the vehicle does not say: trust ours
                mavlink.MAV_LANDED_STATE_ON_GROUND,
            )
            waited = state.t_s - self._touchdown_s >= DISARM_WAIT_LANDED_S
            if state.t_s >= self._disarm_at_s and (landed or waited):
                self._disarm_attempts += 1
                self._pending = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,))

    # ----- the loop ---------------------------------------------------------------------------

    def _check_link(self, now: float) -> None:
        cfg = self.config
        vehicle = self.link.vehicle
        if vehicle is None:
            return
        if now - vehicle.last_heartbeat_s > cfg.link_timeout_wall_s:
            if self._airborne:
                self._vehicle_land("lost link", f"no heartbeat for {cfg.link_timeout_wall_s:g} s")
            else:
                self._event("lost link", "no vehicle heartbeat", "abort")
                self._finish(EXIT_ABORTED, "aborted: lost link")
            return
        if now - self._last_state_wall > cfg.stale_timeout_wall_s:
            if self._airborne:
                self._vehicle_land(
                    "stale telemetry", f"no fresh state for {cfg.stale_timeout_wall_s:g} s"
                )
            elif self.phase in (Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARMING):
                self._event("stale telemetry", "no ATTITUDE + LOCAL_POSITION_NED", "abort")
                self._finish(EXIT_ABORTED, "aborted: no telemetry")
        judgement = self.obedience.judge(
            vehicle, self.profile, self.phase, self._airborne, self._landed_since is not None
        )
        if judgement is None:
            return
        if judgement.verdict is Verdict.DISTRUST:
            self._distrust(judgement.kind, judgement.detail)
        elif judgement.verdict is Verdict.LANDED:
            self._say(judgement.detail)
            code = EXIT_OK if not self.report.failsafes else EXIT_FAILSAFE
            self._finish(code, "landed and disarmed")
        else:
            mode = self.profile.control_mode
            self._event(judgement.kind, judgement.detail, "stop (vehicle in charge)")
            self._finish(EXIT_ABORTED, f"vehicle left {mode.lower()}")

    def _handle_interrupts(self) -> None:
        if self._interrupts == self._handled_interrupts:
            return
        self._handled_interrupts = self._interrupts
        if self._interrupts >= 2:
            if self.phase in AIRBORNE or self.phase is Phase.DISARMING:
                self._vehicle_land("interrupted twice", "second interrupt")
            else:
                self._finish(EXIT_INTERRUPTED, "interrupted")
            return
        if self.phase in (Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD):
            assert self._last_state is not None
            self._say("interrupted: landing and disarming")
            self.report.failsafes.append(
                FailsafeEvent(self._last_state.t_s, "interrupted", "signal", "land and disarm")
            )
            self._pending_event = "interrupted: land and disarm"
            if self.phase is Phase.TRAJECTORY:
                self.laws.identified = self.laws.estimate()
            self._start_landing(self._last_state.t_s)
        elif self.phase is Phase.ARMING:
            # Arming may already be accepted: disarm rather than leave it spinning.
            self._set_phase(Phase.DISARMING)
            self._disarm_at_s = -math.inf
            self._touchdown_s = -math.inf
        elif self.phase not in (Phase.LANDING, Phase.DISARMING):
            self._finish(EXIT_INTERRUPTED, "interrupted before take-off")

    def _choose_profile(self, heartbeat_autopilot: int) -> bool:
        """Take the flight stack's profile; False (the flight refused) when it cannot fly the
        chosen output."""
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
                self._event("unsupported output", refusal, "abort")
                self._finish(EXIT_ABORTED, f"refused: {refusal}")
                return False
        return True

    def _start_preflight(self) -> None:
        """Read the stack's pre-flight parameters (none on PX4), then configure."""
        self._preflight_queue = list(self.profile.preflight_params)
        if not self._preflight_queue:
            self._configure()
            return
        self._set_phase(Phase.PREFLIGHT)
        self._advance_preflight()

    def _configure(self) -> None:
        self._config_queue = message_intervals(self.config, self.profile, self.motor_feed.watching)
        self._set_phase(Phase.CONFIGURE)
        self._advance_commands()

    def run(
        self, wait_vehicle_s: float = 30.0, handle_signals: bool = True, freeze_gc: bool = False
    ) -> FlightReport:
        """Fly; returns the report (its exit_code says how it ended). Never raises on the
        vehicle's behaviour; raises :class:`~companion.link.LinkError` subclasses only for
        a vehicle that never appears.

        ``freeze_gc`` (for a process that exists to fly, like ``companion fly``): once the
        controllers are built, everything allocated so far is exempt from the cyclic garbage
        collector, whose full passes over the imported libraries would stall the loop."""
        previous = self._install_signals() if handle_signals else {}
        self._freeze_gc = freeze_gc
        try:
            self._run(wait_vehicle_s)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self._fill_report()
        return self.report

    def _run(self, wait_vehicle_s: float) -> None:
        self._say(waiting_text(self.link.url, wait_vehicle_s))
        try:
            vehicle = self.link.wait_vehicle(wait_vehicle_s)
        except LinkError as exc:
            self._event("no vehicle", str(exc), "abort")
            self._finish(EXIT_ABORTED, f"aborted: {exc}")
            return
        self._say(f"vehicle {vehicle.system_id}/{vehicle.component_id} found")
        if not self._choose_profile(vehicle.autopilot):
            return
        self.laws.prebuild()
        if self._freeze_gc:
            gc.collect()
            gc.freeze()
        self._last_state_wall = self.clock()
        self._start_preflight()
        clock = self.clock
        link = self.link
        kick_s = self.config.kick_wall_s
        scheduler = self._scheduler
        setpoints = self.setpoints
        while self.phase is not Phase.DONE:
            if self._interrupts != self._handled_interrupts:
                self._handle_interrupts()
                if self.phase is Phase.DONE:
                    break
            wait = setpoints.last_wall_s + kick_s - clock()
            link.pump(0.0 if wait < 0.0 else (MAX_WAIT_S if wait > MAX_WAIT_S else wait))
            states = link.take_states()
            feed = self.motor_feed
            reports = link.take_motor_reports()  # taken always: unused ones are dropped
            if feed.active:
                feed.take(reports, states, self.phase is Phase.PRESTREAM)
            if states:
                now = clock()
                if not self._believe(states, now):
                    break
                state = states[-1]
                self._last_state = state
                self._last_state_wall = now
                if scheduler.poll(state.t_s) is not None:
                    self._tick(state, now)
                elif setpoints.last is not None:
                    # Hold the last command between ticks; a lock-step vehicle needs one
                    # setpoint per step to advance.
                    setpoints.resend()
            now = clock()
            link.service(now)
            if self.phase is Phase.DONE:
                break
            if self._pending is not None or not self._airborne:
                # In flight with no command out, there is nothing to advance.
                self._advance_commands()
            if self.phase is Phase.DONE:
                break
            if now - setpoints.last_wall_s >= kick_s:
                # Keep setpoints flowing (a lock-step vehicle advances only on them). No
                # state came for a kick period: a per-motor command computed from the last
                # one is not resent; the vehicle is asked to hold level instead.
                if setpoints.last is None:
                    setpoints.idle(self._last_state)
                elif self._airborne and setpoints.motors:
                    setpoints.level_hold(self._last_state)
                else:
                    setpoints.resend()
            self._check_link(now)
            if self.log is not None:
                self.log.poll(now)
        self.profiling.stop()

    def _fill_report(self) -> None:
        rep = self.report
        rep.overruns = self._scheduler.overruns
        rep.missed_ticks = self._scheduler.missed_ticks
        self.profiling.fill(rep)
        self.tracking.fill(rep, 1.0 / self.config.rate_hz)
        rep.identified = self.laws.identified
        self.motor_feed.fill(rep)
        s = self.link.stats
        rep.link = {
            "received": s.received,
            "sent": s.sent,
            "bad_packets": s.bad_packets,
            "foreign": s.foreign,
            "foreign_address": s.foreign_address,
            "implausible_states": self._gate.failed,
            "echoes_judged": self.setpoints.follow.reports,
            "echoes_exact": self.setpoints.follow.exact,
            "echoes_foreign": self.setpoints.follow.foreign,
            "command_resends": s.command_resends,
            "statustext": s.statustexts[-20:],
        }
        signing = getattr(self.link, "signing", None)
        if signing is not None:
            rep.link["signing"] = signing.counters.as_dict()
        if self.log is not None:
            self.log.poll(math.inf)

"""The flight runtime: the coordinator that flies one flight over a link."""

from __future__ import annotations

import gc
import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

from companion.connect_url import waiting_text
from companion.control import Controller, Trajectory
from companion.flightlog import FlightLog
from companion.flood_probe import FloodProbe
from companion.follow_monitor import FollowMonitor
from companion.link import AutopilotProfile, Link, LinkError
from companion.runtime.airborne import AirbornePhases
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
from companion.runtime.ground import DISARM_SPOOL_DOWN_S, GroundPhases
from companion.runtime.handshake import Commander
from companion.runtime.identification_health import (
    IdentificationReporter,
    identification_failsafe,
)
from companion.runtime.interrupts import Interrupts, interrupt_step
from companion.runtime.laws import ControllerFactory, FlightLaws
from companion.runtime.motor_feed import AppliedControllerFactory, MotorOutputFeed
from companion.runtime.obedience import ObedienceWatch
from companion.runtime.pacing import may_kick, stepped_states
from companion.runtime.phase import (
    AIRBORNE,
    Abort,
    Disarm,
    Distrust,
    Finish,
    Go,
    InterruptLand,
    Land,
    NominalHold,
    Phase,
    Step,
    Stop,
    VehicleDisarmed,
    VehicleLand,
    transition,
)
from companion.runtime.profiling import TickProfile
from companion.runtime.record import FlightRecord
from companion.runtime.references import ReferenceFollower
from companion.runtime.report import FlightReport, TrackingStats, link_counters
from companion.runtime.setpoints import SetpointSender
from companion.runtime.vehicle_checks import VehicleChecks
from companion.scheduler import DeadlineScheduler
from companion.state import VehicleState
from companion.telemetry_gate import TelemetryGate
from companion.vehicle import Vehicle

MAX_WAIT_S = 0.01
SAME_CYCLE_S = 1e-6
"""Vehicle times this close are the same cycle (states in ms, motor outputs in us)."""
MS_PER_S = 1000.0


class FlightRuntime:
    """Flies one flight over a :class:`~companion.link.Link`: the loop, its tick and the one
    transition path that applies the steps of the phases, of the failsafes, of the
    interrupts (:mod:`~companion.runtime.interrupts`), of the checks of the vehicle
    (:mod:`~companion.runtime.vehicle_checks`) and of the identification's health
    (:mod:`~companion.runtime.identification_health`)."""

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
        self.clock = wall_clock
        self.report = FlightReport()
        self.record = FlightRecord(
            self.report, log, sys.stderr if err is None else err, link.send_statustext
        )
        """The messages, failsafe events and log rows."""
        self._say = self.record.say
        self.phase = Phase.CONFIGURE
        self._airborne = False
        period_ms = MS_PER_S / self.config.rate_hz
        # Prefetching needs the period in whole milliseconds (the telemetry's resolution).
        whole_ms = abs(period_ms - round(period_ms)) < 1e-9
        self.references = ReferenceFollower(round(period_ms) if whole_ms else None)
        self._scheduler = DeadlineScheduler(1.0 / self.config.rate_hz)
        self._last_state: VehicleState | None = None
        self._last_state_wall = -math.inf
        self.commander = Commander(link, self.config)
        self.ground = GroundPhases(self.commander, self.config, self.report, self._say)
        """The commands of the phases on the ground."""
        self._phase_start_s: float | None = None
        self.interrupts = Interrupts()
        self.identification = IdentificationReporter(link, self._say)
        self.tracking = TrackingStats()
        self.profiling = TickProfile()
        self._failsafe_land_sent = False
        self._freeze_gc = False
        self._gate = TelemetryGate(self.config.gate)
        follow = FollowMonitor()
        self.setpoints = SetpointSender(link, nominal, self.config, follow, wall_clock)
        self.obedience = ObedienceWatch(nominal, follow, self.config.output == OUTPUT_MOTORS)
        self.checks = VehicleChecks(self.config, self._gate, self.obedience)
        self.motor_feed = MotorOutputFeed(nominal, self.config, applied_factory, self._say)
        self.laws = FlightLaws(nominal, controller_factory, self.config.adaptive, self.motor_feed)
        self.airborne = AirbornePhases(self.config, trajectory, self.references, self.laws)
        """The references and ends of the phases in the air."""
        cfg = self.config
        self._late_answers_possible = cfg.output == OUTPUT_MOTORS and not cfg.lockstep
        """A real-time vehicle flies an answer only if it arrived before its next cycle."""
        floodable = self._late_answers_possible and link.signing is None
        self.probe = FloodProbe(cfg.flood_probe_every_ticks if floodable else 0)
        """Which airborne ticks leave their state unanswered (:mod:`companion.flood_probe`)."""
        self._last_tick_s: float | None = None
        self.late_periods = 0
        """Periods flown on an older command than the answer to their first state (a late
        answer), that the identifier was told of."""

    # ----- reporting ---------------------------------------------------------------------

    @property
    def _last_t_s(self) -> float | None:
        """The vehicle time of the last state; None before the first."""
        return None if self._last_state is None else self._last_state.t_s

    def _event(self, kind: str, detail: str, action: str) -> None:
        self.record.event(self._last_t_s, kind, detail, action)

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

    # ----- references ----------------------------------------------------------------------

    def _start_takeoff(self, state: VehicleState) -> None:
        takeoff = self.airborne.take_off(state)
        self._set_phase(Phase.TAKEOFF)
        end = np.round(takeoff.climb.end_nwu_m, 2)
        self._say(f"armed; taking off to {end} (NWU) in {takeoff.climb.duration_s:.1f} s")

    def _start_trajectory(self, t_s: float) -> None:
        self.airborne.fly_trajectory(t_s)
        self._set_phase(Phase.TRAJECTORY)
        self._say("flying the trajectory")

    def _start_landing(self, t_s: float, controller: Controller | None = None) -> None:
        if not self.airborne.land(t_s, self._last_state, controller):
            return
        self._set_phase(Phase.LANDING)
        self._say("landing")

    # ----- commands ------------------------------------------------------------------------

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
            pending = self.commander.command(profile.land_command, profile.land_params)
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

    @property
    def profile(self) -> AutopilotProfile:
        """The flight stack's profile; resolved from the vehicle's heartbeat in :meth:`run`."""
        return self.ground.profile

    def _advance_commands(self) -> None:
        self._apply(self.ground.advance(self.phase, self._last_t_s))

    def _apply(self, step: Step) -> None:
        """The one transition path: what a step says happens next (:mod:`.phase`)."""
        if step is None:
            return
        if type(step) is Go:
            self._go(step.phase)
        elif type(step) is Land:
            assert self._last_state is not None
            self._start_landing(self._last_state.t_s, step.controller)
        elif type(step) is VehicleLand:
            self._vehicle_land(step.kind, step.detail)
        elif type(step) is Abort:
            self._abort(step.kind, step.detail)
        elif type(step) is Stop:
            self._event(step.kind, step.detail, step.action)
            self._finish(step.code, step.outcome)
        elif type(step) is Distrust:
            self._distrust(step.kind, step.detail)
        elif type(step) is NominalHold:
            self._event(step.kind, step.detail, step.action)
            self.laws.fall_back_to_nominal(step.identified)
            self.report.extra["identifier_healthy"] = False
            assert self._last_state is not None
            self.airborne.hold(self._last_state.t_s, self._last_state)
            self._set_phase(Phase.HOLD)
        elif type(step) is InterruptLand:
            self._say("interrupted: landing and disarming")
            self.record.note(self._last_t_s, step.kind, step.detail, step.action)
            if self.phase is Phase.TRAJECTORY:
                self.laws.identified = self.laws.estimate()
            assert self._last_state is not None
            self._start_landing(self._last_state.t_s)
        elif type(step) is Disarm:
            self._set_phase(Phase.DISARMING)
            self.ground.enter_disarming(-math.inf, -math.inf)
        elif type(step) is Finish:
            self._finish(step.code, step.outcome)
        elif type(step) is VehicleDisarmed:
            self._say(step.detail)
            code = EXIT_OK if not self.report.failsafes else EXIT_FAILSAFE
            self._finish(code, "landed and disarmed")
        else:  # Disarmed
            code = EXIT_OK if not self.report.failsafes else EXIT_FAILSAFE
            if self.interrupts.count:
                code = EXIT_INTERRUPTED
            self._say("landed and disarmed")
            self._finish(code, "landed and disarmed")

    def _go(self, phase: Phase) -> None:
        """Enter ``phase``: its reference in the air, its first command on the ground."""
        if phase is Phase.TRAJECTORY or phase is Phase.DISARMING:
            assert self._last_state is not None
            t = self._last_state.t_s
            if phase is Phase.TRAJECTORY:
                self._start_trajectory(t)
            else:  # touched down
                self._say("touched down; motors to idle, disarming")
                self._set_phase(Phase.DISARMING)
                self.ground.enter_disarming(t + DISARM_SPOOL_DOWN_S, t)
            return
        self._set_phase(phase)
        if phase is Phase.CONFIGURE:
            self.ground.configure(self.motor_feed.watching)
        if phase in (Phase.PREFLIGHT, Phase.CONFIGURE, Phase.OFFBOARD):
            self._advance_commands()
        elif phase is Phase.ARMING:
            self.ground.enter_arming()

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
        step = self.airborne.before_control(self.phase, state)
        if step is not None:
            self._apply(step)
        ref = self.references.at(t)
        step = self.checks.disobeying(state, ref)
        if step is not None:
            self._apply(step)
            return
        laws = self.laws
        controller = laws.current
        assert controller is not None
        clock = self.clock
        law0 = clock()
        if self.motor_feed.aligner is not None and laws.feed_motor_outputs(controller, t):
            self.report.extra.setdefault("warnings", []).append("motor outputs stopped")
        if self._late_answers_possible:
            self._pair_late_period(controller, state.t_s)
        step = laws.control(controller, state, ref)
        law_us = (clock() - law0) * 1e6
        if step is None or not estimate_is_finite(step[1]) or not step[1].healthy:
            failsafe = identification_failsafe(self.phase, laws, step)
            self._apply(failsafe)
            if type(failsafe) is not NominalHold:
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
            self.record.row(state, ref, out, cmds, thrust_norm, est, self.phase,
                            setpoints.last_wall_s)  # fmt: skip
        if controller is laws.flight:
            self.identification.report(t, controller)
        if self.phase is Phase.LANDING:
            self._apply(self.airborne.landing_step(state, self.link.vehicle))
        if self._airborne:
            self.references.prefetch(t)

    def _pair_late_period(self, controller: Controller, t_s: float) -> None:
        """The period this tick (state of vehicle time ``t_s``) ends began with the cycle of
        the last tick's state, whose motor outputs came with this state: when they are an
        older command of ours than the answer to that state (it arrived after the cycle),
        the flight law's identifier is told so (``flew``, an adaptive law's)."""
        start_s = self._last_tick_s
        self._last_tick_s = t_s
        flew = getattr(controller, "flew", None)
        vehicle = self.link.vehicle
        if flew is None or vehicle is None or start_s is None:
            return
        for echo_s, pwm in vehicle.motor_echoes:
            if abs(echo_s - start_s) < SAME_CYCLE_S:
                outputs = self.nominal.normalized_from_pwm(np.array(pwm)).tolist()
                stamp_s = self.setpoints.follow.sent_stamp(outputs)
                if stamp_s is not None and stamp_s < start_s and flew(stamp_s):
                    self.late_periods += 1
                return

    def _idle_transitions(self, state: VehicleState) -> None:
        if self.phase is Phase.PRESTREAM:
            if self._phase_start_s is None:
                self._phase_start_s = state.t_s
            if state.t_s - self._phase_start_s >= self.config.prestream_s:
                if self.motor_feed.watching:
                    flight = self.motor_feed.decide()
                    if flight is not None:
                        self.laws.prebuilt_flight_law(flight)
                self._go(Phase.OFFBOARD)
        elif self.phase is Phase.ARMING and self.ground.arm_accepted:
            self._start_takeoff(state)
        elif self.phase is Phase.DISARMING and self.ground.pending is None:
            self.ground.disarm_when_landed(state.t_s, self.link.vehicle)

    # ----- the loop ---------------------------------------------------------------------------

    def run(
        self, wait_vehicle_s: float = 30.0, handle_signals: bool = True, freeze_gc: bool = False
    ) -> FlightReport:
        """Fly; returns the report (its exit_code says how it ended). Never raises on the
        vehicle's behaviour; raises :class:`~companion.link.LinkError` subclasses only for
        a vehicle that never appears.

        ``freeze_gc`` (for a process that exists to fly, like ``companion fly``): once the
        controllers are built, everything allocated so far is exempt from the cyclic garbage
        collector, whose full passes over the imported libraries would stall the loop."""
        self._freeze_gc = freeze_gc
        try:
            with self.interrupts.signals(handle_signals):
                self._run(wait_vehicle_s)
        finally:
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
        refusal = self.ground.choose_profile(vehicle.autopilot)
        if refusal is not None:
            self._apply(refusal)
            return
        self.laws.prebuild()
        if self._freeze_gc:
            gc.collect()
            gc.freeze()
        self._last_state_wall = self.clock()
        self._apply(self.ground.start())
        clock = self.clock
        link = self.link
        kick_s = self.config.kick_wall_s
        lockstep = self.config.lockstep
        link.lockstep = lockstep
        scheduler = self._scheduler
        setpoints = self.setpoints
        interrupts = self.interrupts
        checks = self.checks
        probe = self.probe
        while self.phase is not Phase.DONE:
            if interrupts.pending:
                self._apply(interrupt_step(self.phase, interrupts.take()))
                if self.phase is Phase.DONE:
                    break
            wait = setpoints.last_wall_s + kick_s - clock()
            if wait < 0.0 and not self._may_kick(lockstep):
                wait = MAX_WAIT_S
            link.pump(0.0 if wait < 0.0 else (MAX_WAIT_S if wait > MAX_WAIT_S else wait))
            states, stepped = stepped_states(link.take_states(), self.phase, lockstep)
            if stepped:
                feed = self.motor_feed
                reports = link.take_motor_reports()  # taken always: unused ones are dropped
                if feed.active:
                    feed.take(reports, states, self.phase is Phase.PRESTREAM)
            if states:
                now = clock()
                step = checks.implausible(states, now)
                if step is not None:
                    self._apply(step)
                    break
                state = states[-1]
                self._last_state = state
                self._last_state_wall = now
                if scheduler.poll(state.t_s) is not None:
                    if not (self._airborne and probe.skip()):
                        self._tick(state, now)
                elif setpoints.last is not None:
                    # Hold the last command between ticks; a lock-step vehicle needs one
                    # setpoint per step to advance.
                    setpoints.hold(state)
            now = clock()
            link.service(now)
            if self.phase is Phase.DONE:
                break
            if stepped and (self.ground.pending is not None or not self._airborne):
                # In flight with no command out, there is nothing to advance.
                self._advance_commands()
            if self.phase is Phase.DONE:
                break
            if now - setpoints.last_wall_s >= kick_s and self._may_kick(lockstep):
                # Keep setpoints flowing (a lock-step vehicle advances only on them). No
                # state came for a kick period: a per-motor command computed from the last
                # one is not resent; the vehicle is asked to hold level instead.
                if setpoints.last is None:
                    setpoints.idle(self._last_state)
                elif self._airborne and setpoints.motors:
                    setpoints.level_hold(self._last_state)
                else:
                    setpoints.resend()
            touched_down = self.airborne.landed_since is not None
            self._apply(checks.link_step(link.vehicle, now, self._last_state_wall, self.phase,
                                         self._airborne, self.profile, touched_down,
                                         judge=stepped))  # fmt: skip
            if self.log is not None:
                self.log.poll(now)
        self.profiling.stop()

    def _may_kick(self, lockstep: bool) -> bool:
        """:func:`~companion.runtime.pacing.may_kick` for this flight now."""
        sent_any = self.setpoints.last is not None
        return may_kick(lockstep, self.phase, sent_any, self._last_state is not None)

    def _fill_report(self) -> None:
        rep = self.report
        rep.overruns = self._scheduler.overruns
        rep.missed_ticks = self._scheduler.missed_ticks
        self.profiling.fill(rep)
        self.tracking.fill(rep, 1.0 / self.config.rate_hz)
        rep.identified = self.laws.identified
        self.motor_feed.fill(rep)
        rep.link = link_counters(
            self.link.stats,
            self._gate.failed,
            self.setpoints.follow,
            self.link.signing,
        )
        rep.link["flood_probe_states"] = self.probe.skipped
        if self._late_answers_possible:
            rep.extra["late_answer_periods"] = self.late_periods
        if self.log is not None:
            self.log.poll(math.inf)

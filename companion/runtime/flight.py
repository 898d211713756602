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

from companion import frames
from companion.connect_url import waiting_text
from companion.control import (
    SATURATION_AXES,
    Controller,
    ControlOutput,
    MotorCommandMap,
    ParameterEstimate,
    Trajectory,
    TrajectoryPoint,
    max_collective_thrust_n,
)
from companion.flightlog import FlightLog, table_line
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
from companion.motor_outputs import MotorOutputAligner, MotorOutputModel
from companion.runtime.config import (
    EXIT_ABORTED,
    EXIT_FAILSAFE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNTRUSTED,
    OUTPUT_ATTITUDE,
    OUTPUT_MOTORS,
    FlightConfig,
)
from companion.runtime.finite import estimate_is_finite, output_is_finite
from companion.runtime.motor_feed import (
    MIN_MOTOR_OUTPUT_RATE_HZ,
    MOTOR_OUTPUT_STALE_S,
    MOTOR_OUTPUTS_AUTO,
    choose_motor_outputs,
)
from companion.runtime.phase import AIRBORNE, Phase
from companion.runtime.profiling import _cpu_times_s
from companion.runtime.references import Brake
from companion.runtime.report import FailsafeEvent, FlightReport
from companion.scheduler import DeadlineScheduler
from companion.state import VehicleState
from companion.takeoff import Takeoff
from companion.telemetry_gate import FollowMonitor, TelemetryGate
from companion.trajectory import Transition, transition_duration_s
from companion.vehicle import Vehicle, VehicleFileError

ControllerFactory = Callable[[Vehicle, bool], Controller]
"""Builds a controller on a vehicle belief; the bool asks for the adaptive variant."""
AppliedControllerFactory = Callable[[Vehicle, str], Controller]
"""Builds the adaptive flight law whose identifier the runtime feeds with the vehicle's
reported motor outputs of the given kind (``pwm`` or ``rpm``; see
:meth:`companion.adaptive.AdaptiveController.observe`)."""


NO_MOTOR_COMMANDS = [math.nan] * 4
"""The table's motor commands on the attitude path (the vehicle allocates)."""
NO_P_DIAGONAL = [math.nan] * 7
"""The table's P diagonal for a controller without an identifier."""


ECHO_HZ = 50.0
"""Rate asked for the vehicle's echo of the setpoints it flies (ATTITUDE_TARGET on the
attitude path, ACTUATOR_OUTPUT_STATUS on the motor path)."""
TELEMETRY_CONTROL = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
TELEMETRY_SLOW = (
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
)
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
        self.factory = controller_factory
        self.config = config or FlightConfig()
        self.log = log
        self.err = sys.stderr if err is None else err
        self.clock = wall_clock
        self.report = FlightReport()
        self.phase = Phase.CONFIGURE
        self._airborne = False
        self._offboard_checked: tuple[int, bool] | None = None
        self._next_ref: tuple[float, TrajectoryPoint] | None = None
        period_ms = MS_PER_S / self.config.rate_hz
        # Prefetching needs the period in whole milliseconds (the telemetry's resolution).
        self._period_ms = round(period_ms) if abs(period_ms - round(period_ms)) < 1e-9 else None
        self._scheduler = DeadlineScheduler(1.0 / self.config.rate_hz)
        self._controller: Controller | None = None
        self._flight_controller: Controller | None = None
        self._ref_fn: Callable[[float], TrajectoryPoint] | None = None
        self._ref_t0 = 0.0
        self._phase_end_s = math.inf
        self._last_ref: TrajectoryPoint | None = None
        self._last_state: VehicleState | None = None
        self._last_state_wall = -math.inf
        self._last_setpoint_wall = -math.inf
        self._last_setpoint: Callable[[], None] | None = None
        self._pending: PendingCommand | None = None
        self._config_queue: list[tuple[int, float, bool]] = []
        self.profile: AutopilotProfile = PX4_PROFILE
        """The flight stack's profile; resolved from the vehicle's heartbeat in :meth:`run`."""
        self._preflight_queue: list[str] = []
        self._param_read: PendingParam | None = None
        self._phase_start_s: float | None = None
        self._ground: VehicleState | None = None
        self._takeoff: Takeoff | None = None
        self._landed_since: float | None = None
        self._interrupts = 0
        self._handled_interrupts = 0
        self._pending_event = ""
        self._gcs_schedule = StreamSchedule()
        self._gcs_events = EventWatch()
        self._traj_err: list[float] = []
        self._traj_sat: list[bool] = []
        self._traj_sat_axes = [0] * len(SATURATION_AXES)
        self._compute_us: list[float] = []
        self._controller_us: list[float] = []
        self._presend_us: list[float] = []
        self._decode_us: list[float] = []
        self._presend_wall = 0.0
        self._motor_map = MotorCommandMap(nominal)
        self._max_thrust_n = max_collective_thrust_n(nominal)
        self._first_tick: tuple[float, float] | None = None
        self._last_tick: tuple[float, float] | None = None
        self._identified: ParameterEstimate | None = None
        self._seen_offboard = False
        self._failsafe_land_sent = False
        self._disarm_at_s = math.inf
        self._touchdown_s = math.inf
        self._disarm_attempts = 0
        self._arm_accepted = False
        self._controller_error = ""
        self._prebuilt: dict[str, Controller] = {}
        self._first_tick_cpu_s: tuple[float, float] | None = None
        self._freeze_gc = False
        self._gate = TelemetryGate(self.config.gate)
        self._echo_check = FollowMonitor(expiring=not self.config.lockstep)
        self._echoes_judged = (0, 0)
        self._armed_seen = False
        self._sys_states_judged = 0
        self._hover_thrust_norm = min(
            1.0, nominal.mass_kg * nominal.gravity_m_s2 / self._max_thrust_n
        )
        self.applied_factory = applied_factory
        self._motor_watch = self._wants_motor_outputs()
        # per motor-output message seen while streaming before arming: (count, first, last t)
        self._motor_seen: dict[str, tuple[int, float, float]] = {}
        self._aligner: MotorOutputAligner | None = None
        self._motor_message = ""
        self._motor_stopped_said = False
        self._motor_since_s: float | None = None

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
        self.phase = phase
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

    def _follow(self, fn: Callable[[float], TrajectoryPoint], t0: float, duration: float):
        self._ref_fn = fn
        self._ref_t0 = t0
        self._phase_end_s = t0 + duration
        self._next_ref = None

    def _reference(self, t_s: float) -> TrajectoryPoint:
        assert self._ref_fn is not None
        ahead = self._next_ref
        if ahead is not None and ahead[0] == t_s:
            ref = ahead[1]
        else:
            ref = self._ref_fn(t_s - self._ref_t0)
        self._next_ref = None
        self._last_ref = ref
        return ref

    def _prefetch_reference(self, t_s: float) -> None:
        """Sample the reference for the next period's expected state time now, after the
        setpoint went out: the vehicle is busy then, and the next tick finds it ready.

        The reference is a function of time only, so a prefetched point is the point the
        tick would compute; a state at another time computes its own."""
        step_ms = self._period_ms
        if step_ms is None or self._ref_fn is None:
            return
        # The states' times are whole milliseconds over MS_PER_S (see link.state_from_fields).
        t_next = (round(t_s * MS_PER_S) + step_ms) / MS_PER_S
        self._next_ref = (t_next, self._ref_fn(t_next - self._ref_t0))

    def _start_takeoff(self, state: VehicleState) -> None:
        cfg = self.config
        takeoff = Takeoff.plan(
            state.pos_nwu_m, float(state.euler_rad[2]), self.trajectory.sample(0.0),
            cfg.takeoff_speed_m_s, cfg.takeoff_min_s, cfg.settle_s,
        )  # fmt: skip
        self._takeoff = takeoff
        self._ground = state
        self._yaw_shift = takeoff.yaw_shift_rad
        self._follow(takeoff.sample, state.t_s, takeoff.duration_s)
        self._controller = self._take_prebuilt("takeoff") or self.factory(self.nominal, False)
        self._set_phase(Phase.TAKEOFF)
        end = np.round(takeoff.climb.end_nwu_m, 2)
        self._say(f"armed; taking off to {end} (NWU) in {takeoff.climb.duration_s:.1f} s")

    def _prebuild_controllers(self) -> None:
        """Build the take-off and flight controllers before the loop starts: the first build
        of a law can take a large fraction of a second (imports, gain design), which in the
        loop would stall a lock-step vehicle and count as an overrun against a real one."""
        try:
            self._prebuilt = {
                "takeoff": self.factory(self.nominal, False),
                "flight": self.factory(self.nominal, self.config.adaptive),
            }
        except Exception:  # built again when needed, where a failure is reported as before
            self._prebuilt = {}

    def _take_prebuilt(self, which: str) -> Controller | None:
        return self._prebuilt.pop(which, None)

    def _start_trajectory(self, t_s: float) -> None:
        shift = getattr(self, "_yaw_shift", 0.0)

        sample = self.trajectory.sample

        def fn(t: float) -> TrajectoryPoint:
            p = sample(t)
            if shift == 0.0:
                return p
            return p.with_yaw(p.yaw_rad + shift)

        self._follow(fn, t_s, float(self.trajectory.duration_s))
        if self._flight_controller is None:
            self._start_flight_law()
        self._controller = self._flight_controller
        self._set_phase(Phase.TRAJECTORY)
        self._say("flying the trajectory")

    def _start_flight_law(self) -> None:
        """Hand the climb to the flight law once airborne: the paper identifies at take-off,
        so the trajectory starts on identified parameters rather than on the nominal ones."""
        self._flight_controller = self._take_prebuilt("flight") or self._build_flight_law()
        self._controller = self._flight_controller

    def _build_flight_law(self) -> Controller:
        """The flight law: fed with the reported motor outputs when they are used."""
        aligner = self._aligner
        if aligner is not None and self.applied_factory is not None:
            return self.applied_factory(self.nominal, aligner.kind)
        return self.factory(self.nominal, self.config.adaptive)

    # ----- motor outputs (the attitude path's identification) --------------------------------

    def _wants_motor_outputs(self) -> bool:
        cfg = self.config
        return (
            cfg.output == OUTPUT_ATTITUDE
            and cfg.adaptive
            and cfg.motor_outputs == MOTOR_OUTPUTS_AUTO
        )

    def _take_motor_reports(self, states: list[VehicleState]) -> None:
        """Buffer the states and motor-output reports for the identifier, or (while streaming
        before arming) count the reports to judge their rate."""
        reports = self.link.take_motor_reports()
        aligner = self._aligner
        if aligner is not None:
            for st in states:
                aligner.add_state(st.t_s, st)
            for r in reports:
                if r.message == self._motor_message:
                    aligner.add_report(r.t_s, r.values)
            return
        if self.phase is not Phase.PRESTREAM:
            return
        seen = self._motor_seen
        for r in reports:
            n, t0, t1 = seen.get(r.message, (0, r.t_s, r.t_s))
            seen[r.message] = (n + 1, min(t0, r.t_s), max(t1, r.t_s))

    def _decide_motor_outputs(self) -> None:
        """After streaming before arming: identify from the motor outputs if they come fast
        enough, else say once that the attitude path identifies the mass only."""
        self._motor_watch = False
        rates = {
            message: ((n - 1) / (t1 - t0) if n >= 2 and t1 > t0 else 0.0)
            for message, (n, t0, t1) in self._motor_seen.items()
        }
        choice = choose_motor_outputs(rates)
        info: dict[str, Any] = {"rates_hz": rates, "used": False}
        self.report.extra["motor_outputs"] = info
        if choice is None or self.applied_factory is None:
            if choice is not None:
                why = "the controller cannot take them"
            else:
                came = ", ".join(f"{m} at {r:.0f} Hz" for m, r in rates.items()) or "none came"
                why = f"none at {MIN_MOTOR_OUTPUT_RATE_HZ:g} Hz or more ({came})"
            self._say(f"motor outputs not used: {why}; identifying the mass only")
            return
        message, kind = choice
        try:
            flight = self.applied_factory(self.nominal, kind)
        except Exception as exc:  # a law that cannot be built so: mass only, as without
            self._say(f"motor outputs not used: {type(exc).__name__}: {exc}; mass only")
            return
        self._prebuilt["flight"] = flight
        self._aligner = MotorOutputAligner(MotorOutputModel(self.nominal), kind)
        self._motor_message = message
        info.update(used=True, kind=kind, message=message, rate_hz=rates[message])
        self._say(
            f"motor outputs: {message} at {rates[message]:.0f} Hz; "
            "identifying mass and inertia from them"
        )

    def _feed_identifier(self, controller: Controller, t_s: float) -> None:
        """The periods the motor outputs cover now, to the flight law's identifier."""
        aligner = self._aligner
        assert aligner is not None
        ready = aligner.take_ready()
        latest = aligner.latest_report_s
        if not self._motor_stopped_said and (latest is None or t_s - latest > MOTOR_OUTPUT_STALE_S):
            self._motor_stopped_said = True
            last = "none yet" if latest is None else f"the last at {latest:.3f} s"
            self._say(f"motor outputs stopped at {t_s:.3f} s ({last}): "
                      "identification waits for them")  # fmt: skip
            self.report.extra.setdefault("warnings", []).append("motor outputs stopped")
        if controller is not self._flight_controller:
            return  # the nominal take-off law: the flight law identifies from its start
        observe = controller.observe  # type: ignore[attr-defined]
        for s in ready:
            observe(s.state, s.torque_flu_n_m, s.thrust_n, s.omega_rad_s)

    def _current_ref_point(self, t_s: float) -> TrajectoryPoint:
        if self._ref_fn is not None:
            return self._reference(t_s)
        s = self._last_state
        assert s is not None
        zero = np.zeros(3)
        return TrajectoryPoint(t_s, s.pos_nwu_m, zero, zero, zero, zero, s.euler_rad[2], 0, 0)

    def _start_hold(self, t_s: float) -> None:
        brake = Brake(self._current_ref_point(t_s), self.config.brake_s)
        self._follow(brake.sample, t_s, self.config.brake_s + self.config.hold_s)
        self._set_phase(Phase.HOLD)

    def _landing_controller(self) -> Controller:
        est = self._identified
        if est is not None and est.healthy and estimate_is_finite(est):
            try:
                return self.factory(self.nominal.with_body(est.mass_kg, est.inertia_kg_m2), False)
            except VehicleFileError:
                pass
        return self.factory(self.nominal, False)

    def _start_landing(self, t_s: float, controller: Controller | None = None) -> None:
        if self._ground is None:
            return
        cfg = self.config
        brake = Brake(self._current_ref_point(t_s), cfg.brake_s)
        stop = brake.end_pos_nwu_m
        ground_z = float(self._ground.pos_nwu_m[2]) - cfg.land_below_ground_m
        end = np.array([stop[0], stop[1], ground_z])
        duration = transition_duration_s(stop[2] - ground_z, cfg.descent_speed_m_s, 1.0)
        yaw = brake.end_yaw_rad
        descent = Transition(tuple(stop), tuple(end), duration, yaw, yaw)

        def fn(t: float) -> TrajectoryPoint:
            return brake.sample(t) if t < cfg.brake_s else descent.sample(t - cfg.brake_s)

        self._follow(fn, t_s, cfg.brake_s + duration)
        self._controller = controller or self._landing_controller()
        self._landed_since = None
        self._set_phase(Phase.LANDING)
        self._say("landing")

    # ----- commands ------------------------------------------------------------------------

    def _command(self, command: int, params: tuple[float, ...]) -> PendingCommand:
        return self.link.start_command(
            command,
            params,
            timeout_s=self.config.command_timeout_wall_s,
            retries=self.config.command_retries,
        )

    def _abort(self, kind: str, detail: str) -> None:
        airborne = self.phase in AIRBORNE
        if airborne and self.phase is not Phase.LANDING and self._last_state is not None:
            self._event(kind, detail, "landing")
            self._start_landing(self._last_state.t_s, self.factory(self.nominal, False))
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
        if self._identified is not None or self._flight_controller is not None:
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
        """Airborne: the vehicle is where the commands take it (not tilted beyond
        ``max_tilt_rad``, within ``max_tracking_error_m`` of the reference); False after the
        failsafe when it is not."""
        cfg = self.config
        roll, pitch, _ = state.euler_rad.tolist()
        tilt = math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))
        if tilt > cfg.max_tilt_rad:
            self._distrust(
                "not following commands",
                f"tilt {math.degrees(tilt):.0f} deg beyond {math.degrees(cfg.max_tilt_rad):.0f}",
            )
            return False
        error = math.dist(state.pos_nwu_m.tolist(), ref.pos_nwu_m.tolist())
        if error > cfg.max_tracking_error_m:
            self._distrust(
                "not following commands",
                f"{error:.2f} m from the reference (at most {cfg.max_tracking_error_m:g} m)",
            )
            return False
        return True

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
                msg_id, rate, _ = self._config_queue[0]
                self._pending = self.link.set_message_interval(
                    msg_id,
                    rate,
                    timeout_s=self.config.command_timeout_wall_s,
                    retries=self.config.command_retries,
                )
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
            self._param_read = self.link.start_param_read(
                self._preflight_queue[0],
                timeout_s=self.config.command_timeout_wall_s,
                retries=self.config.command_retries,
            )
            return
        self._configure()

    def _on_command_error(self, error: CommandError) -> None:
        if self.phase is Phase.CONFIGURE:
            msg_id, _, essential = self._config_queue.pop(0)
            name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else msg_id
            self._say(f"message interval for {name} not set: {error}")
            if essential:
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

    def _send_idle(self, state: VehicleState | None) -> None:
        self._echo_check.forget()
        t = 0.0 if state is None else state.t_s
        armed = self.link.vehicle is not None and self.link.vehicle.armed
        if self.config.output == OUTPUT_MOTORS:

            def send() -> None:
                self.link.send_actuator_controls(t, np.zeros(4), armed, self.config.lockstep)
        else:
            yaw = 0.0 if state is None else float(state.euler_rad[2])
            q = frames.quat_from_euler(np.array([0.0, 0.0, yaw]))

            def send() -> None:
                self.link.send_attitude_target(t, q, np.zeros(3), 0.0)

        self._emit(send)

    def _send_level_hold(self, state: VehicleState | None) -> None:
        """Level attitude at the nominal hover thrust: what the motor path sends while no
        fresh state arrives (the vehicle's own attitude loop keeps it upright; a per-motor
        command from an old state could flip it)."""
        self._echo_check.forget()
        t = 0.0 if state is None else state.t_s
        yaw = 0.0 if state is None else float(state.euler_rad[2])
        q = frames.quat_from_euler(np.array([0.0, 0.0, yaw]))
        thrust = self._hover_thrust_norm
        link = self.link

        def send() -> None:
            link.send_attitude_target(t, q, np.zeros(3), thrust)

        self._emit(send)

    def _send_output(self, out: ControlOutput) -> tuple[list[float], float]:
        cfg = self.config
        link = self.link
        # normalized_thrust of companion.control, on plain floats.
        thrust_norm = out.thrust_n / self._max_thrust_n
        thrust_norm = 0.0 if thrust_norm < 0.0 else (1.0 if thrust_norm > 1.0 else thrust_norm)
        if cfg.output == OUTPUT_MOTORS:
            cmds = self._motor_map.commands(out.motor_thrust_n)
            self._echo_check.sent_motors(cmds, out.t_s)
            t_s, lockstep = out.t_s, cfg.lockstep

            def send() -> None:
                link.send_actuator_controls(t_s, cmds, True, lockstep)
        else:
            cmds = NO_MOTOR_COMMANDS
            self._echo_check.sent_attitude(
                np.asarray(out.attitude_target_nwu_flu, dtype=float).tolist(), thrust_norm
            )

            def send() -> None:
                link.send_attitude_target(
                    out.t_s, out.attitude_target_nwu_flu, out.rate_target_flu_rad_s, thrust_norm
                )

        self._presend_wall = self.clock()
        self._emit(send)
        return cmds, thrust_norm

    def _emit(self, send: Callable[[], None], now: float | None = None) -> None:
        send()
        self._last_setpoint = send
        self._last_setpoint_wall = self.clock() if now is None else now

    # ----- the control tick ----------------------------------------------------------------

    def _tick(self, state: VehicleState, wall0: float) -> None:
        """One control tick on a fresh ``state`` noticed at ``wall0`` (the wall clock)."""
        t = state.t_s
        if self._first_tick is None:
            self._first_tick = (t, wall0)
            self._first_tick_cpu_s = _cpu_times_s()
        self._last_tick = (t, wall0)
        self.report.ticks += 1
        if self.log is not None:
            self.log.vehicle_time(t)
        if not self._airborne:
            self._send_idle(state)
            self._idle_transitions(state)
            return
        if self.phase is Phase.TAKEOFF and t >= self._phase_end_s:
            self._start_trajectory(t)
        elif (
            self.phase is Phase.TAKEOFF
            and self._flight_controller is None
            and self._takeoff is not None
            and self._takeoff.flight_law_takes_over(t - self._ref_t0, state.pos_nwu_m)
        ):
            self._start_flight_law()
        elif self.phase is Phase.TRAJECTORY and t >= self._phase_end_s:
            self._identified = self._controller_estimate()
            self._start_landing(t)
        elif self.phase is Phase.HOLD and t >= self._phase_end_s:
            self._start_landing(t, self._controller)
        ref = self._reference(t)
        if not self._check_obeys(state, ref):
            return
        controller = self._controller
        assert controller is not None
        clock = self.clock
        law0 = clock()
        if self._aligner is not None:
            try:
                self._feed_identifier(controller, t)
            except Exception as exc:  # reported through the identifier failsafe below
                self._controller_error = f"motor-output identification: {exc}"
                self._aligner = None
        step = self._control(controller, state, ref)
        law_us = (clock() - law0) * 1e6
        if step is None or not estimate_is_finite(step[1]) or not step[1].healthy:
            if not self._identification_failsafe(state, step):
                return
            controller = self._controller
            assert controller is not None
            ref = self._reference(t)
            step = self._control(controller, state, ref)
            if step is None:
                self._vehicle_land("controller failure", "the nominal controller failed too")
                return
        out, est = step
        cmds, thrust_norm = self._send_output(out)
        self._compute_us.append((self._last_setpoint_wall - wall0) * 1e6)
        self._presend_us.append((self._presend_wall - wall0) * 1e6)
        self._decode_us.append(getattr(self.link, "last_datagram_s", 0.0) * 1e6)
        self._controller_us.append(law_us)
        if self.phase is Phase.TRAJECTORY:
            self._traj_err.append(math.dist(state.pos_nwu_m.tolist(), ref.pos_nwu_m.tolist()))
            self._traj_sat.append(any(np.asarray(out.saturated).tolist()))
            for i, short in enumerate(np.asarray(out.saturated_axes).tolist()):
                self._traj_sat_axes[i] += short
            if controller is self._flight_controller:
                self._identified = est
        if self.log is not None:
            self._log_row(state, ref, out, cmds, thrust_norm, est)
        if controller is self._flight_controller and self._gcs_schedule.due(t):
            self._report_identification(t, controller)
        if self.phase is Phase.LANDING:
            self._check_landed(state)
        if self._airborne:
            self._prefetch_reference(t)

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

    def _control(
        self, controller: Controller, state: VehicleState, ref: TrajectoryPoint
    ) -> tuple[ControlOutput, ParameterEstimate] | None:
        """One update; None when the law raised or gave a non-finite command."""
        try:
            out = controller.update(state, ref)
            est = controller.estimate()
        except Exception as exc:  # a failing control law must not stop the setpoints
            self._controller_error = f"{type(exc).__name__}: {exc}"
            return None
        if not output_is_finite(out):
            self._controller_error = "non-finite command"
            return None
        return out, est

    def _controller_estimate(self) -> ParameterEstimate | None:
        if self._flight_controller is None:
            return self._identified
        # The identifier's own estimate (it may not be adopted by the law yet)
        est = self._flight_controller.identified()
        return est if estimate_is_finite(est) else self._identified

    def _identification_failsafe(
        self, state: VehicleState, step: tuple[ControlOutput, ParameterEstimate] | None
    ) -> bool:
        """Swap to the nominal controller and hold; False when there is nothing to swap to."""
        if self._controller is not self._flight_controller or self._flight_controller is None:
            self._vehicle_land(
                "controller failure", f"{self.phase.value} controller: {self._controller_error}"
            )
            return False
        if step is None:
            kind, detail = "controller failure", self._controller_error
        elif not estimate_is_finite(step[1]):
            kind, detail = "NaN estimate", "the identifier's estimate is not finite"
        else:
            kind, detail = "identifier unhealthy", "the identifier froze itself (diverging)"
            self._identified = step[1]
        self._event(kind, detail, "identification stopped; nominal parameters; hold then land")
        self._controller = self.factory(self.nominal, False)
        self._flight_controller = None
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
        numbers = [
            *ref.pos_nwu_m.tolist(),
            *ref.vel_nwu_m_s.tolist(),
            ref.yaw_rad,
            *state.pos_nwu_m.tolist(),
            *state.vel_nwu_m_s.tolist(),
            *state.euler_rad.tolist(),
            *state.rate_flu_rad_s.tolist(),
            out.thrust_n,
            *np.asarray(out.torque_flu_n_m, dtype=float).tolist(),
            *np.asarray(out.motor_thrust_n, dtype=float).tolist(),
            *cmds,
            thrust_norm,
            *np.asarray(out.attitude_target_nwu_flu, dtype=float).tolist(),
        ]
        inertia = np.asarray(est.inertia_kg_m2, dtype=float).tolist()
        (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = inertia
        p_diag = NO_P_DIAGONAL if est.covariance is None else np.diag(est.covariance).tolist()
        line = table_line(
            state.t_s,
            self.phase.value,
            numbers,
            np.asarray(out.saturated).tolist(),
            [est.mass_kg, ixx, ixy, ixz, iyy, iyz, izz, *p_diag],
            est.healthy,
            self._pending_event,
        )
        self.log.row_line(line, self._last_setpoint_wall)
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
        descended = t >= self._phase_end_s - 0.25 * (self._phase_end_s - self._ref_t0)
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
        if t > self._phase_end_s + cfg.land_timeout_s and self.phase is Phase.LANDING:
            self._vehicle_land("landing timeout", "no touchdown detected")

    def _idle_transitions(self, state: VehicleState) -> None:
        if self.phase is Phase.PRESTREAM:
            if self._phase_start_s is None:
                self._phase_start_s = state.t_s
            if state.t_s - self._phase_start_s >= self.config.prestream_s:
                if self._motor_watch:
                    self._decide_motor_outputs()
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
        if vehicle.sys_states != self._sys_states_judged:
            self._sys_states_judged = vehicle.sys_states
            if self._landed_while_flying(vehicle.landed_state):
                return
        # The mode changes only with a heartbeat: judge it once per heartbeat and phase kind.
        echoes = (vehicle.attitude_targets, vehicle.motor_output_reports)
        if self._airborne and echoes != self._echoes_judged:
            judged, self._echoes_judged = self._echoes_judged, echoes
            if self._flies_someone_else(vehicle, judged):
                return
        seen = (vehicle.heartbeats, self._airborne)
        if seen == self._offboard_checked:
            return
        self._offboard_checked = seen
        if self._disarmed_while_flying(vehicle.armed):
            return
        in_charge = self.profile.in_charge(vehicle.base_mode, vehicle.custom_mode)
        if self._seen_offboard and not in_charge and self._airborne:
            mode = self.profile.control_mode
            self._event(
                f"{mode.lower()} lost", f"the vehicle left {mode}", "stop (vehicle in charge)"
            )
            self._finish(EXIT_ABORTED, f"vehicle left {mode.lower()}")
        elif in_charge:
            self._seen_offboard = True

    def _disarmed_while_flying(self, armed: bool) -> bool:
        """Judge a heartbeat's armed flag; True when it ended the flight.

        Airborne, a vehicle seen armed that reports disarmed was disarmed by someone else
        (or by its own failsafe): nothing the companion sends flies it any more. In the
        landing, on the ground, it is the vehicle's own auto-disarm: landed."""
        if armed:
            self._armed_seen = self._armed_seen or self._airborne
            return False
        if not (self._airborne and self._armed_seen):
            return False
        if self.phase is Phase.LANDING and self._landed_since is not None:
            self._say("the vehicle disarmed itself on the ground")
            code = EXIT_OK if not self.report.failsafes else EXIT_FAILSAFE
            self._finish(code, "landed and disarmed")
            return True
        self._distrust("disarmed", "the vehicle reports disarmed while flying")
        return True

    def _landed_while_flying(self, landed_state: int) -> bool:
        """Judge EXTENDED_SYS_STATE's landed state; True when it ended the flight: on the
        trajectory (well clear of the ground) a vehicle that says it is on the ground is not
        where the companion flies it."""
        if self.phase is not Phase.TRAJECTORY or landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND:
            return False
        self._distrust("landed", "the vehicle reports on the ground during the trajectory")
        return True

    def _flies_someone_else(self, vehicle: Any, judged: tuple[int, int]) -> bool:
        """Judge the vehicle's new echo of the setpoints it flies; True when it ended the
        flight (the echo matched none of the recent setpoints twice in a row)."""
        follow = self._echo_check
        if self.config.output == OUTPUT_MOTORS:
            pwm = vehicle.motor_outputs_pwm_us
            if vehicle.motor_output_reports == judged[1] or pwm is None:
                return False
            verdict = follow.reported_motors(
                self.nominal.normalized_from_pwm(np.array(pwm)).tolist(),
                vehicle.motor_outputs_time_s,
            )
            if verdict.reason.startswith("motor outputs off"):
                self._distrust("disarmed", "the vehicle's motor outputs are off while flying")
                return True
        else:
            target = vehicle.attitude_target
            if vehicle.attitude_targets == judged[0] or target is None:
                return False
            q = frames.quat_ned_frd_to_nwu_flu(np.array(target[0])).tolist()
            verdict = follow.reported_attitude(q, target[1])
        if verdict.ok:
            return False
        self._distrust("not following commands", verdict.reason)
        return True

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
                self._identified = self._controller_estimate()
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
        rate = self.config.rate_hz
        echo = (
            mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS
            if self.config.output == OUTPUT_MOTORS
            else mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET
        )
        self._config_queue = [(m, rate, True) for m in TELEMETRY_CONTROL] + [
            (m, self.config.slow_telemetry_hz, False) for m in TELEMETRY_SLOW
        ]
        # Non-essential: a vehicle that does not echo is flown unchecked on this point.
        self._config_queue.append((echo, ECHO_HZ, False))
        if self._motor_watch:
            # not essential: without them the attitude path identifies the mass only
            self._config_queue += [
                (m, self.config.motor_output_rate_hz, False)
                for m in self.profile.motor_report_messages
            ]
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
        self._prebuild_controllers()
        if self._freeze_gc:
            gc.collect()
            gc.freeze()
        self._last_state_wall = self.clock()
        self._start_preflight()
        clock = self.clock
        link = self.link
        kick_s = self.config.kick_wall_s
        scheduler = self._scheduler
        while self.phase is not Phase.DONE:
            if self._interrupts != self._handled_interrupts:
                self._handle_interrupts()
                if self.phase is Phase.DONE:
                    break
            wait = self._last_setpoint_wall + kick_s - clock()
            link.pump(0.0 if wait < 0.0 else (MAX_WAIT_S if wait > MAX_WAIT_S else wait))
            states = link.take_states()
            if self._motor_watch or self._aligner is not None:
                self._take_motor_reports(states)
            if states:
                now = clock()
                if not self._believe(states, now):
                    break
                state = states[-1]
                self._last_state = state
                self._last_state_wall = now
                if scheduler.poll(state.t_s) is not None:
                    self._tick(state, now)
                elif self._last_setpoint is not None:
                    # Hold the last command between ticks; a lock-step vehicle needs one
                    # setpoint per step to advance.
                    self._emit(self._last_setpoint)
            now = clock()
            link.service(now)
            if self.phase is Phase.DONE:
                break
            if self._pending is not None or not self._airborne:
                # In flight with no command out, there is nothing to advance.
                self._advance_commands()
            if self.phase is Phase.DONE:
                break
            if now - self._last_setpoint_wall >= self.config.kick_wall_s:
                # Keep setpoints flowing (a lock-step vehicle advances only on them). No
                # state came for a kick period: a per-motor command computed from the last
                # one is not resent; the vehicle is asked to hold level instead.
                if self._last_setpoint is None:
                    self._send_idle(self._last_state)
                elif self._airborne and self.config.output == OUTPUT_MOTORS:
                    self._send_level_hold(self._last_state)
                else:
                    self._emit(self._last_setpoint)
            self._check_link(now)
            if self.log is not None:
                self.log.poll(now)
        if self._first_tick_cpu_s is not None and self.report.ticks > 0:
            user_s, system_s = _cpu_times_s()
            ticks = self.report.ticks
            self.report.extra["cpu_us_per_tick"] = (
                (user_s + system_s - sum(self._first_tick_cpu_s)) / ticks * 1e6
            )
            self.report.extra["system_cpu_us_per_tick"] = (
                (system_s - self._first_tick_cpu_s[1]) / ticks * 1e6
            )

    def _fill_report(self) -> None:
        rep = self.report
        rep.overruns = self._scheduler.overruns
        rep.missed_ticks = self._scheduler.missed_ticks
        if self._first_tick is not None and self._last_tick is not None:
            rep.sim_s = self._last_tick[0] - self._first_tick[0]
            rep.wall_s = self._last_tick[1] - self._first_tick[1]
        if self._traj_err:
            err = np.asarray(self._traj_err)
            rep.rms_position_error_m = float(np.sqrt(np.mean(err**2)))
            rep.max_position_error_m = float(err.max())
            rep.saturation_fraction = float(np.mean(self._traj_sat))
            period_s = 1.0 / self.config.rate_hz
            rep.saturation_s = {
                axis: n * period_s
                for axis, n in zip(SATURATION_AXES, self._traj_sat_axes, strict=True)
            }
        rep.trajectory_ticks = len(self._traj_err)
        if self._compute_us:
            rep.compute_us_median = float(np.median(self._compute_us))
            rep.extra["controller_us_median"] = float(np.median(self._controller_us))
            rep.extra["controller_us_mean"] = float(np.mean(self._controller_us))
            rep.extra["presend_us_median"] = float(np.median(self._presend_us))
            rep.extra["decode_us_median"] = float(np.median(self._decode_us))
        rep.identified = self._identified
        if self._aligner is not None:
            rep.extra["motor_outputs"].update(
                paired=self._aligner.paired,
                dropped=self._aligner.dropped,
                reports=self._aligner.reports,
            )
        s = self.link.stats
        rep.link = {
            "received": s.received,
            "sent": s.sent,
            "bad_packets": s.bad_packets,
            "foreign": s.foreign,
            "foreign_address": s.foreign_address,
            "implausible_states": self._gate.failed,
            "echoes_judged": self._echo_check.reports,
            "command_resends": s.command_resends,
            "statustext": s.statustexts[-20:],
        }
        signing = getattr(self.link, "signing", None)
        if signing is not None:
            rep.link["signing"] = signing.counters.as_dict()
        if self.log is not None:
            self.log.poll(math.inf)

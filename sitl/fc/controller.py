"""The mode machine of the PX4-like flight controller: arming, modes, the offboard handshake,
failsafes and the land detector; which loop drives the motors is :mod:`sitl.fc.output`.

Pure core: every call takes the simulated time ``t_s`` and the sensor
:class:`~sitl.sensors.Measurement`; :meth:`FlightController.update` returns the normalised
motor command. The loops are :mod:`sitl.fc.position`, :mod:`sitl.fc.attitude` and
:mod:`sitl.fc.mixer`, run by :mod:`sitl.fc.output`; see :mod:`sitl.fc` for what is emulated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from companion.vehicle import MOTOR_COUNT, Vehicle
from sitl.errors import FlightControllerError
from sitl.fc.attitude import (
    yaw_of,
)
from sitl.fc.land_detector import LandDetector
from sitl.fc.modes import (
    ACCEPTED,
    CANONICAL_MODES,
    HOLD,
    LAND,
    OFFBOARD,
    POSCTL,
    POSITION_MODES,
    SUPPORTED_MODES,
    TAKEOFF,
    FlightMode,
    LandedState,
    Reply,
    Result,
    SetpointKind,
    Severity,
    StatusEvent,
)
from sitl.fc.output import OutputSelection
from sitl.fc.params import PARAM_SPECS, param_refusal
from sitl.fc.setpoints import parse_attitude_setpoint, parse_motor_setpoint
from sitl.sensors import FlatMeasurement

if TYPE_CHECKING:
    from sitl.sensors import Measurement

OFFBOARD_STREAM_MAX_GAP_S = 0.5
"""OFFBOARD needs setpoints at >= 2 Hz: the last two at most this far apart, the newest too."""

TAKEOFF_REACHED_M = 0.15


class FlightController(OutputSelection):
    """A PX4-like multicopter flight controller (see the module docstring): the mode machine
    here, which loop drives the motors in :class:`~sitl.fc.output.OutputSelection`.

    Args:
        vehicle: the vehicle file the autopilot is configured with (allocation, inertia for
            the rate loop, motor curves); the SITL passes the same truth file the plant flies.
        params: overrides of :data:`PARAM_SPECS` defaults (``MPC_THR_HOVER`` defaults to the
            vehicle's exact hover thrust fraction).
    """

    def __init__(self, vehicle: Vehicle, params: dict[str, float] | None = None) -> None:
        super().__init__(vehicle)
        self.vehicle = vehicle
        self.params: dict[str, float] = {name: spec.default for name, spec in PARAM_SPECS.items()}
        self.armed = False
        hover = vehicle.mass_kg * vehicle.gravity_m_s2 / self.max_thrust_n
        self.params["MPC_THR_HOVER"] = float(min(max(hover, 0.05), 0.95))
        for name, value in (params or {}).items():
            reply = self.set_param(name, value)
            if not reply.accepted:
                raise FlightControllerError(reply.reason)

        self.mode: FlightMode = POSCTL
        self._land = LandDetector()
        self._land_thrust = self._thrust_for_land_detector
        self.events: list[StatusEvent] = []

        self._last_t: float | None = None
        self._armed_at = 0.0
        self._failsafe_since: float | None = None

        self._sp_kind = SetpointKind.NONE
        self._sp_times: tuple[float, float] = (-math.inf, -math.inf)
        self._sp_q: tuple[float, float, float, float] | None = None
        self._sp_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._sp_rate_given: tuple[bool, bool, bool] = (False, False, False)
        self._sp_thrust: float | None = None
        self._sp_type_mask = 0
        self._sp_motors: list[float] = [0.0] * MOTOR_COUNT
        self._sp_motors_armed = False

        self._capture_pending = True
        self._pos_target = [0.0, 0.0, 0.0]
        self._yaw_target = 0.0

    # ------------------------------------------------------------ parameters

    def set_param(self, name: str, value: float) -> Reply:
        """Set a parameter within its range (PARAM_SET); failsafe timeouts only down while
        armed (:func:`sitl.fc.params.param_refusal`)."""
        refusal = param_refusal(self.params, name, value, self.armed)
        if refusal is not None:
            return Reply(Result.DENIED, refusal)
        self.params[name] = float(value)
        return ACCEPTED

    # ------------------------------------------------------------ status

    def _say(self, t_s: float, severity: Severity, text: str) -> None:
        self.events.append(StatusEvent(t_s, severity, text))

    def take_events(self) -> list[StatusEvent]:
        """The announcements since the last call (the shell sends them as STATUSTEXT)."""
        out, self.events = self.events, []
        return out

    @property
    def in_failsafe(self) -> bool:
        """True while a setpoint-loss failsafe (Hold, then Land) is running."""
        return self._failsafe_since is not None

    @property
    def landed_state(self) -> LandedState:
        """ON_GROUND or IN_AIR, as the land detector says."""
        return self._land.state

    @property
    def extended_landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE's landed_state: take-off and landing phases included."""
        if self._land.state == LandedState.IN_AIR and self.armed:
            if self.mode == LAND:
                return LandedState.LANDING
            if self.mode == TAKEOFF:
                return LandedState.TAKEOFF
        return self.landed_state

    def offboard_stream_ok(self, t_s: float) -> bool:
        """True while setpoints stream at >= 2 Hz (what OFFBOARD needs to be accepted)."""
        newest, previous = self._sp_times
        return (
            t_s - newest <= OFFBOARD_STREAM_MAX_GAP_S
            and newest - previous <= OFFBOARD_STREAM_MAX_GAP_S
        )

    # ------------------------------------------------------------ commands

    def start_airborne(self, t_s: float) -> None:
        """Begin armed, in the air, holding position (the plant is reset hovering)."""
        self.armed = True
        self._armed_at = t_s
        self._land.flew = True
        self._land.state = LandedState.IN_AIR
        self.mode = HOLD
        self._capture_pending = True

    def command_arm(self, t_s: float, arm: bool, force: bool = False) -> Reply:
        """COMPONENT_ARM_DISARM."""
        if arm:
            if self.armed:
                return ACCEPTED
            if self.mode == OFFBOARD and not self.offboard_stream_ok(t_s):
                return Reply(Result.DENIED, "Arming denied: no offboard setpoints")
            if self.mode == LAND and not force:
                return Reply(Result.DENIED, "Arming denied: in AUTO.LAND")
            self.armed = True
            self._armed_at = t_s
            self._land.flew = self._land.state != LandedState.ON_GROUND
            self._reset_integrators()
            self._capture_pending = True
            self._say(t_s, Severity.INFO, "Armed by external command")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self._land.state != LandedState.ON_GROUND and not force:
            return Reply(Result.DENIED, "Disarming denied: not landed")
        self._disarm(t_s, "Disarmed by external command")
        return ACCEPTED

    def _disarm(self, t_s: float, why: str) -> None:
        self.armed = False
        self._failsafe_since = None
        self._land.rest()
        self._reset_integrators()
        self._say(t_s, Severity.INFO, why)

    def command_set_mode(self, t_s: float, mode: FlightMode) -> Reply:
        """DO_SET_MODE with a PX4 custom mode (also used for NAV_LAND and NAV_TAKEOFF)."""
        if mode not in SUPPORTED_MODES:
            return Reply(Result.DENIED, f"Mode {mode.name} not supported by this vehicle")
        mode = CANONICAL_MODES[mode]
        if mode == OFFBOARD and not self.offboard_stream_ok(t_s):
            return Reply(Result.DENIED, "Offboard denied: no setpoint stream (need >= 2 Hz)")
        if mode == TAKEOFF and not self.armed:
            return Reply(Result.DENIED, "Takeoff denied: disarmed")
        if mode == self.mode:
            self._failsafe_since = None
            return ACCEPTED
        self._enter_mode(t_s, mode, f"Mode: {mode.name}", Severity.INFO)
        self._failsafe_since = None
        return ACCEPTED

    def _enter_mode(self, t_s: float, mode: FlightMode, text: str, severity: Severity) -> None:
        previous = self.mode
        self.mode = mode
        if mode in POSITION_MODES and (previous not in POSITION_MODES or mode == TAKEOFF):
            self._capture_pending = True
            self._position_loop.reset()
        elif mode in POSITION_MODES:
            self._capture_pending = True
        self._say(t_s, severity, text)

    # ------------------------------------------------------------ setpoints

    def _note_setpoint(self, t_s: float, kind: SetpointKind) -> None:
        self._sp_times = (t_s, self._sp_times[0])
        self._sp_kind = kind

    def attitude_setpoint(
        self,
        t_s: float,
        q_ned_frd: Sequence[float],
        rate_frd_rad_s: Sequence[float],
        thrust: float,
        type_mask: int,
    ) -> Reply:
        """SET_ATTITUDE_TARGET: validated, then kept for the attitude loop (applied in OFFBOARD).

        Args:
            q_ned_frd: (w, x, y, z) attitude of FRD in NED (ignored with bit 128).
            rate_frd_rad_s: body rates FRD, feed-forward with an attitude, or the rate
                setpoint without one (each axis ignored with bits 1, 2, 4).
            thrust: collective thrust, fraction 0..1 of the maximum (ignored with bit 64).
            type_mask: ATTITUDE_TARGET_TYPEMASK bits.
        """
        sp = parse_attitude_setpoint(q_ned_frd, rate_frd_rad_s, thrust, type_mask)
        if type(sp) is Reply:
            return sp
        self._sp_q = sp.q_nwu_flu
        self._sp_rates = sp.rate_flu_rad_s
        self._sp_rate_given = sp.rate_given
        if sp.thrust is not None:
            self._sp_thrust = sp.thrust
        self._sp_type_mask = sp.type_mask
        self._note_setpoint(t_s, SetpointKind.ATTITUDE)
        if self.mode == OFFBOARD and sp.q_nwu_flu is not None:
            thrust = self.params["MPC_THR_HOVER"] if sp.thrust is None else sp.thrust
            self._published = (t_s, sp.q_nwu_flu, thrust, sp.type_mask)
        return ACCEPTED

    def actuator_setpoint(self, t_s: float, controls: Sequence[float], armed_flag: bool) -> Reply:
        """HIL_ACTUATOR_CONTROLS: controls[0..3] normalised 0..1 in PX4 motor order.

        ``armed_flag`` is the frame's MAV_MODE_FLAG_SAFETY_ARMED: a frame that says its
        outputs are disarmed commands every motor to 0.
        """
        motors = parse_motor_setpoint(controls)
        if type(motors) is Reply:
            return motors
        self._sp_motors = motors
        self._sp_motors_armed = bool(armed_flag)
        self._note_setpoint(t_s, SetpointKind.MOTORS)
        return ACCEPTED

    # ------------------------------------------------------------ the periodic update

    def update(self, t_s: float, meas: Measurement) -> list[float]:
        """One controller cycle at time ``t_s``: modes, failsafes, landing, motor command.

        Returns the normalised motor command (4 floats, 0..1, PX4 order) to hold until the
        next cycle; also kept in :attr:`motor_command`.
        """
        dt = 0.0 if self._last_t is None else min(max(t_s - self._last_t, 0.0), 0.05)
        self._last_t = t_s
        if type(meas) is FlatMeasurement:
            flat = meas.flat
            pos, vel = flat[6:9], flat[9:12]
        else:
            pos = meas.pos_nwu_m.tolist()
            vel = meas.vel_nwu_m_s.tolist()
        # each check is called only when its first condition holds (a cycle every 4 ms)
        # PX4 raises offboard loss only while armed: a companion that landed, disarmed and
        # stopped streaming leaves the vehicle quietly in Offboard
        if self.mode == OFFBOARD and self.armed:
            self._check_offboard_loss(t_s)
        if self._failsafe_since is not None:
            self._check_failsafe_escalation(t_s)
        if self._capture_pending:
            self._capture(pos, meas)
        hover = self.params["MPC_THR_HOVER"]
        if self._land.update(t_s, pos, vel, self.armed, hover, self._land_thrust):
            self._reset_integrators()
            self._say(t_s, Severity.INFO, "Landing detected")
        if self.armed and self._land.state == LandedState.ON_GROUND:
            self._check_auto_disarm(t_s)
        if self.mode == TAKEOFF:
            self._check_takeoff_done(t_s, pos)
        self.motor_command = self._output(t_s, dt, pos, vel, meas)
        return self.motor_command

    def _check_offboard_loss(self, t_s: float) -> None:
        if self.mode != OFFBOARD:
            return
        if t_s - self._sp_times[0] <= self.params["COM_OF_LOSS_T"]:
            return
        self._enter_mode(t_s, HOLD, "Failsafe: offboard setpoints lost, Hold", Severity.WARNING)
        self._failsafe_since = (
            t_s if (self.armed and self._land.state == LandedState.IN_AIR) else None
        )

    def _check_failsafe_escalation(self, t_s: float) -> None:
        if self._failsafe_since is None or self.mode != HOLD:
            return
        if t_s - self._failsafe_since >= self.params["COM_FAIL_ACT_T"]:
            self._failsafe_since = None
            self._enter_mode(t_s, LAND, "Failsafe: landing", Severity.WARNING)

    def _capture(self, pos: list[float], meas: Measurement) -> None:
        self._capture_pending = False
        self._pos_target = list(pos)
        self._yaw_target = yaw_of(meas.quat_nwu_flu.tolist())
        if self.mode == TAKEOFF:
            self._pos_target[2] = self._land.ground_z + self.params["MIS_TAKEOFF_ALT"]

    def _check_auto_disarm(self, t_s: float) -> None:
        land = self._land
        if not self.armed or land.state != LandedState.ON_GROUND:
            return
        if land.flew:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0.0 and t_s - land.landed_at >= delay:
                self._disarm(t_s, "Disarmed by landing")
        else:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay > 0.0 and t_s - self._armed_at >= delay:
                self._disarm(t_s, "Disarmed: no takeoff")

    def _check_takeoff_done(self, t_s: float, pos: list[float]) -> None:
        if (
            self.mode == TAKEOFF
            and self._land.state == LandedState.IN_AIR
            and pos[2] >= self._pos_target[2] - TAKEOFF_REACHED_M
        ):
            self._enter_mode(t_s, HOLD, "Takeoff complete, Hold", Severity.INFO)

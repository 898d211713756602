"""Test doubles for the companion runtime: scripted PX4-like and ArduCopter-like vehicles on
real loopback UDP (pymavlink on both ends) and a small point-mass controller implementing the
Controller protocol. Used by tests/test_runtime.py, tests/test_runtime_ardupilot.py and
tests/test_companion_fly_cli.py and tests/test_rate_params_cli.py (also from a ``companion fly`` subprocess through
``--controller companion_fakes:make_pd_controller``).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion import frames
from companion.control import (
    ControlOutput,
    ParameterEstimate,
    max_collective_thrust_n,
)
from companion.runtime import FlightConfig
from companion.state import VehicleState
from companion.trajectory import FigureEight
from companion.vehicle import (
    Vehicle,
    default_nominal_path,
    load_vehicle,
)

mavlink = mavutil.mavlink
TESTS = os.path.dirname(os.path.abspath(__file__))
FAKE_CONTROLLER = "companion_fakes:make_pd_controller"
"""``--controller`` for a ``companion fly`` subprocess: :func:`make_pd_controller`."""
SHORT_FLIGHT = ["--duration", "3", "--size", "1", "--period", "2", "--altitude", "0.8"]
"""``companion fly`` options of a short flight."""
PX4_OFFBOARD = 6 << 16
NOMINAL = load_vehicle(default_nominal_path())
QUICK_EIGHT = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8, ramp_s=0.5)
"""A short figure eight for the runtime's flights against the fake vehicle."""
FAST_PHASES = MappingProxyType(
    {"takeoff_min_s": 1.5, "settle_s": 0.3, "descent_speed_m_s": 1.0, "brake_s": 0.5}
)
"""Short take-off, settling, descent and braking, for quick flights against the fake."""


def fast_config(**options) -> FlightConfig:
    """A lock-step attitude-path flight with :data:`FAST_PHASES` (``options`` override)."""
    return FlightConfig(**{**FAST_PHASES, "output": "attitude", "lockstep": True, **options})


STEP_S = 0.004
COPTER_STABILIZE = mavlink.COPTER_MODE_STABILIZE
COPTER_GUIDED = mavlink.COPTER_MODE_GUIDED
COPTER_LOITER = mavlink.COPTER_MODE_LOITER
COPTER_LAND = mavlink.COPTER_MODE_LAND
GUID_OPTIONS_THRUST_AS_THRUST = 8
ARDUCOPTER_PARAMS = MappingProxyType(
    {"GUID_OPTIONS": float(GUID_OPTIONS_THRUST_AS_THRUST), "ATC_ANGLE_BOOST": 0.0}
)
"""What the ArduCopter fake answers unless the script says otherwise: ready for the companion."""


class PointMassController:
    """PD position control to a thrust vector; equal motor thrusts; no torque.

    ``fail_after`` updates in, the estimate turns unhealthy (``fail="unhealthy"``) or NaN
    (``fail="nan"``): a stand-in for a diverging identifier.
    """

    def __init__(
        self, vehicle: Vehicle, adaptive: bool, fail_after: int | None = None, fail: str = ""
    ) -> None:
        self.vehicle = vehicle
        self.adaptive = adaptive
        self.fail_after = fail_after if adaptive else None
        self.fail = fail
        self.updates = 0

    def update(self, state: VehicleState, ref) -> ControlOutput:
        self.updates += 1
        if self.fail == "raise" and self.fail_after is not None and self.updates > self.fail_after:
            raise ZeroDivisionError("law blew up")
        m, g = self.vehicle.mass_kg, self.vehicle.gravity_m_s2
        acc = ref.acc_nwu_m_s2 + 6.0 * (ref.pos_nwu_m - state.pos_nwu_m)
        acc = acc + 4.0 * (ref.vel_nwu_m_s - state.vel_nwu_m_s)
        force = m * (acc + np.array([0.0, 0.0, g]))
        force[2] = max(force[2], 0.05 * m * g)
        thrust = float(np.linalg.norm(force))
        z_b = force / thrust
        yaw = ref.yaw_rad
        x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        y_b = np.cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        x_b = np.cross(y_b, z_b)
        euler = frames.euler_from_rotation(np.column_stack([x_b, y_b, z_b]))
        max_each = max_collective_thrust_n(self.vehicle) / 4
        motor = np.full(4, thrust / 4)
        sat = motor > max_each
        motor = np.minimum(motor, max_each)
        return ControlOutput(
            t_s=state.t_s,
            torque_flu_n_m=np.zeros(3),
            thrust_n=float(motor.sum()),
            motor_thrust_n=motor,
            saturated=sat,
            attitude_target_nwu_flu=frames.quat_from_euler(euler),
            rate_target_flu_rad_s=np.zeros(3),
        )

    identifier = None

    def identified(self) -> ParameterEstimate:
        return self.estimate()

    def estimate(self) -> ParameterEstimate:
        failed = self.fail_after is not None and self.updates > self.fail_after
        mass = self.vehicle.mass_kg
        if failed and self.fail == "nan":
            mass = math.nan
        return ParameterEstimate(
            mass_kg=mass,
            inertia_kg_m2=self.vehicle.inertia_kg_m2,
            covariance=np.eye(7) if self.adaptive else None,
            healthy=not (failed and self.fail == "unhealthy"),
        )


def make_pd_controller(vehicle: Vehicle, adaptive: bool) -> PointMassController:
    """Factory for ``--controller companion_fakes:make_pd_controller``."""
    fail = os.environ.get("COMPANION_FAKE_FAIL", "")
    after = int(os.environ.get("COMPANION_FAKE_FAIL_AFTER", "0")) if fail else None
    return PointMassController(vehicle, adaptive, after, fail)


@dataclass
class Script:
    """How the fake vehicle behaves."""

    deny_offboard: bool = False
    ignore_commands: frozenset[int] = frozenset()
    offboard_needs_setpoints: int = 10
    telemetry_stops_at_s: float | None = None
    heartbeats_stop_at_s: float | None = None
    garbage_every: int = 0
    never_send_telemetry: bool = False
    params: dict[str, float] = field(default_factory=dict)
    """Parameters answered to PARAM_REQUEST_READ (by name; others get no answer)."""
    answer_params: bool = True
    leave_guided_at_s: float | None = None
    """ArduCopter fake: the pilot switches to LOITER at this simulated time."""
    spool_up_s: float = 0.0
    """ArduCopter fake: after the first positive thrust on the ground, motors spool this long
    before thrust is applied (MOT_SPOOL_TIME)."""
    spoof_at_s: float | None = None
    """From this simulated time, for ``spoof_for_s``, the telemetry is corrupted (``spoof``)."""
    spoof_for_s: float = 0.05
    spoof: str = ""
    """position: LOCAL_POSITION_NED at 1e30 m; attitude: ATTITUDE at 1e30 rad; clock:
    timestamps 1000 s ahead."""
    servo_output_hz: float = 0.0
    """Send SERVO_OUTPUT_RAW (port 0, ``servo_output_pwm_us`` on servos 1-4) at this rate of
    simulated time; 0: never (the fake has no motors of its own)."""
    servo_output_pwm_us: tuple[int, int, int, int] = (1500, 1500, 1500, 1500)
    servo_output_stops_at_s: float | None = None
    """From this simulated time no more SERVO_OUTPUT_RAW (the stream stopped)."""


@dataclass
class Record:
    """What the fake vehicle saw."""

    commands: list[tuple[int, tuple[float, ...], int]] = field(default_factory=list)
    setpoints: int = 0
    attitude_setpoints: int = 0
    motor_setpoints: int = 0
    companion_heartbeats: list[tuple[int, int, int]] = field(default_factory=list)
    setpoints_before_offboard: int | None = None
    armed_at_s: float | None = None
    disarmed_at_s: float | None = None
    max_altitude_m: float = 0.0
    altitude_at_disarm_m: float | None = None
    lockstep_flags: set[int] = field(default_factory=set)
    statustexts: list[str] = field(default_factory=list)
    message_intervals: dict[int, float] = field(default_factory=dict)
    param_requests: list[tuple[str, int]] = field(default_factory=list)
    """(param_id, param_index) of every PARAM_REQUEST_READ."""
    param_sets: list[tuple[str, float, bool]] = field(default_factory=list)
    """(param_id, value, armed then) of every PARAM_SET (answered with the value kept)."""
    modes: list[int] = field(default_factory=list)
    """ArduCopter fake: every custom mode it entered, in order."""

    def command_ids(self) -> list[int]:
        return [c for c, _, _ in self.commands]

    def mode_requests(self) -> list[tuple[float, float]]:
        """(param1 base mode, param2 custom mode) of every MAV_CMD_DO_SET_MODE."""
        return [(p[0], p[1]) for c, p, _ in self.commands if c == mavlink.MAV_CMD_DO_SET_MODE]


class FakeVehicle:
    """A lock-step PX4-like vehicle on ``udpin:127.0.0.1:<port>`` with a point-mass plant.

    Each setpoint advances the plant one 4 ms step and sends ATTITUDE + LOCAL_POSITION_NED
    at once (as ``sitl serve --lockstep``); heartbeats once per simulated second and once
    per wall second while idle.
    """

    AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4

    def __init__(self, script: Script | None = None, vehicle: Vehicle | None = None) -> None:
        self.script = script or Script()
        self.vehicle = vehicle or load_vehicle(default_nominal_path())
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=1, source_component=1
        )
        self.port = self.conn.port.getsockname()[1]
        self.record = Record()
        self.t_s = 0.0
        self.pos_ned = np.zeros(3)
        self.vel_ned = np.zeros(3)
        self.q_ned_frd = np.array([1.0, 0.0, 0.0, 0.0])
        self.thrust_n = 0.0
        self.armed = False
        self.custom_mode = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._last_hb_sim = -1.0
        self._last_hb_wall = 0.0
        self._sent = 0
        self._last_servo_s = -math.inf

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def __enter__(self) -> FakeVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()

    # ----- plant ----------------------------------------------------------------------

    def _step(self) -> None:
        g = self.vehicle.gravity_m_s2
        m = self.vehicle.mass_kg
        rot = frames.rotation_from_quat(self.q_ned_frd)
        thrust = self.thrust_n if self.armed else 0.0
        acc = rot @ np.array([0.0, 0.0, -thrust / m]) + np.array([0.0, 0.0, g])
        self.vel_ned = self.vel_ned + acc * STEP_S
        self.pos_ned = self.pos_ned + self.vel_ned * STEP_S
        if self.pos_ned[2] > 0.0:
            self.pos_ned[2] = 0.0
            self.vel_ned = np.zeros(3)
        self.t_s = round(self.t_s + STEP_S, 6)
        self.record.max_altitude_m = max(self.record.max_altitude_m, -self.pos_ned[2])

    # ----- MAVLink --------------------------------------------------------------------

    def _heartbeat(self) -> None:
        stop = self.script.heartbeats_stop_at_s
        if stop is not None and self.t_s >= stop:
            return
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, self.AUTOPILOT, base, self.custom_mode, status
        )

    def _telemetry(self) -> None:
        if self.script.never_send_telemetry:
            return
        stop = self.script.telemetry_stops_at_s
        if stop is not None and self.t_s >= stop:
            return
        ms = round(self.t_s * 1000)
        roll, pitch, yaw = frames.euler_from_quat(self.q_ned_frd)
        p, v = self.pos_ned, self.vel_ned
        at = self.script.spoof_at_s
        if at is not None and at <= self.t_s < at + self.script.spoof_for_s:
            if self.script.spoof == "position":
                p = np.full(3, 1e30)
            elif self.script.spoof == "attitude":
                roll = 1e30
            elif self.script.spoof == "clock":
                ms += 1_000_000
        self.conn.mav.attitude_send(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
        self.conn.mav.local_position_ned_send(ms, p[0], p[1], p[2], v[0], v[1], v[2])
        hz = self.script.servo_output_hz
        servo_stop = self.script.servo_output_stops_at_s
        if servo_stop is not None and self.t_s >= servo_stop:
            hz = 0.0
        if hz > 0.0 and self.t_s - self._last_servo_s >= 1.0 / hz - 1e-9:
            self._last_servo_s = self.t_s
            pwm = self.script.servo_output_pwm_us
            self.conn.mav.servo_output_raw_send(round(self.t_s * 1e6), 0, *pwm, 0, 0, 0, 0)
        self._sent += 1
        if self.script.garbage_every and self._sent % self.script.garbage_every == 0:
            self.conn.write(bytes([0xFD, 9, 0, 0, 7]) + os.urandom(20))
        if self._sent % 125 == 0:
            landed = (
                mavlink.MAV_LANDED_STATE_ON_GROUND
                if self.pos_ned[2] > -0.02
                else mavlink.MAV_LANDED_STATE_IN_AIR
            )
            self.conn.mav.extended_sys_state_send(0, landed)

    def _on_setpoint(self) -> None:
        self.record.setpoints += 1
        self._step()
        self._telemetry()
        if self.t_s - self._last_hb_sim >= 1.0:
            self._last_hb_sim = self.t_s
            self._heartbeat()

    def _on_command(self, msg) -> None:
        cmd = int(msg.command)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        self.record.commands.append((cmd, params, int(msg.confirmation)))
        if cmd in self.script.ignore_commands:
            return
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if int(msg.param2) == 6:
                enough = self.record.setpoints >= self.script.offboard_needs_setpoints
                if self.script.deny_offboard or not enough:
                    result = mavlink.MAV_RESULT_DENIED
                else:
                    self.custom_mode = PX4_OFFBOARD
                    self.record.setpoints_before_offboard = self.record.setpoints
            elif int(msg.param2) == 4:
                self.custom_mode = (4 << 16) | (int(msg.param3) << 24)
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1:
                self.armed = True
                self.record.armed_at_s = self.t_s
            else:
                self.armed = False
                self.record.disarmed_at_s = self.t_s
                self.record.altitude_at_disarm_m = -self.pos_ned[2]
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self.custom_mode = (4 << 16) | (6 << 24)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.record.message_intervals[int(msg.param1)] = float(msg.param2)
        self.conn.mav.command_ack_send(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._heartbeat()

    def _on_param_request(self, msg) -> None:
        name = str(msg.param_id)
        self.record.param_requests.append((name, int(msg.param_index)))
        if not self.script.answer_params or name not in self.script.params:
            return
        names = sorted(self.script.params)
        self.conn.mav.param_value_send(
            name.encode("ascii"),
            float(self.script.params[name]),
            mavlink.MAV_PARAM_TYPE_INT32,
            len(names),
            names.index(name),
        )

    def _on_param_set(self, msg) -> None:
        name = str(msg.param_id)
        self.record.param_sets.append((name, float(msg.param_value), self.armed))
        self.script.params[name] = float(msg.param_value)
        names = sorted(self.script.params)
        self.conn.mav.param_value_send(
            name.encode("ascii"), float(msg.param_value), mavlink.MAV_PARAM_TYPE_REAL32,
            len(names), names.index(name),
        )  # fmt: skip

    def _on_attitude_target(self, msg) -> None:
        self.record.attitude_setpoints += 1
        q = np.array(msg.q, dtype=float)
        if np.linalg.norm(q) > 0.5:
            self.q_ned_frd = q / np.linalg.norm(q)
        self.thrust_n = msg.thrust * max_collective_thrust_n(self.vehicle)
        self._on_setpoint()

    def _on_actuator_controls(self, msg) -> None:
        self.record.motor_setpoints += 1
        self.record.lockstep_flags.add(int(msg.flags))
        cmds = np.clip(np.array(msg.controls[:4], dtype=float), 0, 1)
        pwm = self.vehicle.pwm_from_normalized_us(cmds)
        self.thrust_n = float(
            sum(
                float(mo.curve.thrust_at_pwm_n(p))
                for mo, p in zip(self.vehicle.motors, pwm, strict=True)
            )
        )
        self.q_ned_frd = np.array([1.0, 0.0, 0.0, 0.0])
        self._on_setpoint()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            # The first heartbeat goes out as soon as the companion is heard from.
            if now - self._last_hb_wall >= 1.0 and self.conn.clients:
                self._last_hb_wall = now
                self._heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            mtype = msg.get_type()
            if mtype == "HEARTBEAT":
                self.record.companion_heartbeats.append(
                    (msg.type, msg.get_srcSystem(), msg.get_srcComponent())
                )
            elif mtype == "COMMAND_LONG":
                self._on_command(msg)
            elif mtype == "SET_ATTITUDE_TARGET":
                self._on_attitude_target(msg)
            elif mtype == "HIL_ACTUATOR_CONTROLS":
                self._on_actuator_controls(msg)
            elif mtype == "PARAM_REQUEST_READ":
                self._on_param_request(msg)
            elif mtype == "PARAM_SET":
                self._on_param_set(msg)
            elif mtype == "STATUSTEXT":
                self.record.statustexts.append(msg.text)


class ArduCopterFake(FakeVehicle):
    """A lock-step ArduCopter-like vehicle: HEARTBEAT autopilot ARDUPILOTMEGA (3), type
    quadrotor, custom_mode the ArduCopter mode number (starting in STABILIZE).

    As ArduCopter does: MAV_CMD_DO_SET_MODE (param1 CUSTOM_MODE_ENABLED, param2 the mode)
    switches modes without needing setpoints first; MAV_CMD_NAV_LAND switches to LAND; arming
    is refused in LAND; SET_ATTITUDE_TARGET is followed only in GUIDED, its thrust as thrust
    only with GUID_OPTIONS bit 3 (otherwise as a climb rate about 0.5, here a hover); a positive
    thrust on the ground starts the take-off after ``spool_up_s``; HIL_ACTUATOR_CONTROLS is
    ignored. GUID_OPTIONS and ATC_ANGLE_BOOST answer PARAM_REQUEST_READ (``Script.params``
    overrides them). Every setpoint still advances the simulated clock one 4 ms step, so the
    companion's lock-step loop runs whatever the mode.
    """

    AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, script: Script | None = None, vehicle: Vehicle | None = None) -> None:
        script = script or Script()
        script = replace(script, params={**ARDUCOPTER_PARAMS, **script.params})
        super().__init__(script, vehicle)
        self.custom_mode = COPTER_STABILIZE
        self._spool_started_s: float | None = None

    @property
    def guided(self) -> bool:
        return self.custom_mode == COPTER_GUIDED

    def _set_mode(self, mode: int) -> None:
        self.custom_mode = mode
        self.record.modes.append(mode)
        self._heartbeat()

    def _hover(self) -> None:
        """A mode other than GUIDED flies itself: level, holding height."""
        self.q_ned_frd = np.array([1.0, 0.0, 0.0, 0.0])
        self.vel_ned = np.zeros(3)
        self.thrust_n = (
            self.vehicle.mass_kg * self.vehicle.gravity_m_s2 if self.pos_ned[2] < 0 else 0.0
        )

    def _on_attitude_target(self, msg) -> None:
        leave = self.script.leave_guided_at_s
        if leave is not None and self.guided and self.t_s >= leave:
            self._set_mode(COPTER_LOITER)
        thrust_as_thrust = int(self.script.params["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST_AS_THRUST
        if not self.guided or not thrust_as_thrust:
            self._hover()
            self._on_setpoint()
            return
        self.record.attitude_setpoints += 1
        q = np.array(msg.q, dtype=float)
        if np.linalg.norm(q) > 0.5:
            self.q_ned_frd = q / np.linalg.norm(q)
        thrust = msg.thrust * max_collective_thrust_n(self.vehicle)
        on_ground = self.pos_ned[2] >= 0.0
        if on_ground and thrust > 0 and self._spool_started_s is None:
            self._spool_started_s = self.t_s
        spooling = (
            on_ground
            and self._spool_started_s is not None
            and self.t_s - self._spool_started_s < self.script.spool_up_s
        )
        self.thrust_n = 0.0 if spooling else thrust
        if on_ground and thrust <= 0:
            self._spool_started_s = None
        self._on_setpoint()

    def _on_actuator_controls(self, msg) -> None:
        # ArduPilot has no such input: counted, not flown; the clock still steps.
        self.record.motor_setpoints += 1
        self._on_setpoint()

    def _on_command(self, msg) -> None:
        cmd = int(msg.command)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        if cmd not in (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_NAV_LAND) and not (
            cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1
        ):
            super()._on_command(msg)
            return
        self.record.commands.append((cmd, params, int(msg.confirmation)))
        if cmd in self.script.ignore_commands:
            return
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._set_mode(int(msg.param2))
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(COPTER_LAND)
        elif self.custom_mode == COPTER_LAND:
            result = mavlink.MAV_RESULT_DENIED
        else:
            self.armed = True
            self.record.armed_at_s = self.t_s
        self.conn.mav.command_ack_send(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._heartbeat()


def fly_runtime(
    fake,
    nominal,
    trajectory,
    config,
    factory=None,
    interrupt_at_s=None,
    applied_factory=None,
    err=None,
):
    """Fly a :class:`~companion.runtime.FlightRuntime` against a started fake vehicle (on the
    point-mass controller unless ``factory`` is given; ``applied_factory`` as the runtime's),
    interrupting it at the fake's ``interrupt_at_s``; return the report and the fake's
    record. The runtime's news goes to ``err`` (a text stream; by default discarded)."""
    import io

    from companion.link import Link
    from companion.runtime import FlightRuntime

    link = Link(fake.url)
    runtime = FlightRuntime(
        link,
        nominal,
        trajectory,
        factory or (lambda v, adaptive: PointMassController(v, adaptive)),
        config,
        err=io.StringIO() if err is None else err,
        applied_factory=applied_factory,
    )
    if interrupt_at_s is not None:

        def watch():
            while fake.t_s < interrupt_at_s and runtime.phase.value != "done":
                threading.Event().wait(0.005)
            runtime.interrupts.interrupt()

        threading.Thread(target=watch, daemon=True).start()
    report = runtime.run(wait_vehicle_s=5.0, handle_signals=False)
    link.close()
    return report, fake.record


class ThirdParty:
    """Another MAVLink sender on loopback: a ground station or an attacker, with the vehicle's
    own system and component ids unless told otherwise."""

    def __init__(self, port: int, system_id: int = 1, component_id: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=system_id, source_component=component_id
        )

    def close(self) -> None:
        self.conn.close()


def fly_subprocess(*args: str, **kwargs) -> subprocess.Popen:
    """``companion fly ARGS`` as a subprocess (stdout and stderr piped, text) that can import
    this module (for :data:`FAKE_CONTROLLER`)."""
    env = dict(os.environ, PYTHONPATH=TESTS + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "fly", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        **kwargs,
    )

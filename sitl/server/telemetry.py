"""The server's telemetry: what each message says about the simulation, in MAVLink frames.

:class:`Telemetry` builds every message the server streams or is asked for from the
:class:`~sitl.simulation.Simulation` at its current tick (NED/FRD, converted with
:mod:`companion.frames` only; each tick's values computed once, in :class:`Snapshot`) and
sends the streams that are due. The hot messages (ATTITUDE, LOCAL_POSITION_NED) come out as
(:class:`companion.wire.FrameEncoder`, payload) pairs on unsigned links, the rest as pymavlink
messages.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion import frames, wire
from companion.esc_status import ESC_STATUS_ID, pack_esc_status
from sitl import fc as fcm
from sitl.sensors import FlatMeasurement, Measurement
from sitl.server.endpoint import COMPONENT_ID, SYSTEM_ID, Endpoint
from sitl.simulation import Simulation

HOME_LAT_DEG_E7 = 473977420
HOME_LON_DEG_E7 = 85455940
HOME_ALT_MM = 488000
"""HOME_POSITION: PX4 SITL's default home (Zurich); the local origin NED (0, 0, 0)."""
BATTERY_MV = 12150
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255
"""AUTOPILOT_VERSION flight_sw_version: behaves like PX4 v1.14.0 release."""
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)
SENSORS_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
SENSORS_HEALTHY = (
    SENSORS_PRESENT
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_LOGGING
    | mavlink.MAV_SYS_STATUS_GEOFENCE
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
"""SYS_STATUS health: as PX4 (streams/SYS_STATUS.hpp), a component without an error is healthy
whether present or not, so the health bits are a superset of the present ones. The geofence
has no fence and so no breach: a clear bit is what ground stations (MAVProxy) read as a breach."""

# Telemetry the server can stream, and its default rate in Hz (0: off until requested).
DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 0.0,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.0,
    ESC_STATUS_ID: 0.0,
}
MOTOR_OUTPUT_STREAMS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
        ESC_STATUS_ID,
    }
)
"""Streams of the mixer's outputs: like PX4's (which send only when the uORB topic was
published since), each sends at most once per flight-controller cycle, however short the
interval asked for; see docs/sitl.md for the rates PX4 and ArduPilot allow."""
RAD_S_PER_RPM = 2.0 * math.pi / 60.0
ESC_VOLTAGE_V = BATTERY_MV / 1000.0

REQUESTABLE = frozenset(DEFAULT_RATES_HZ) | {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
STATUSTEXT_LEN = 50
"""STATUSTEXT's text field, bytes: longer texts go out in MAVLink 2 chunks."""
# the frame conversions of companion.frames are per-axis sign flips: taken from it once so the
# per-tick telemetry converts plain floats (bit for bit what the ndarray functions give)
_NED_SIGN = tuple(frames.nwu_to_ned(np.ones(3)).tolist())
_FRD_SIGN = tuple(frames.flu_to_frd(np.ones(3)).tolist())
_QUAT_SIGN = tuple(frames.quat_nwu_flu_to_ned_frd(np.ones(4)).tolist())
_ATTITUDE_ENCODER = wire.FrameEncoder(wire.ATTITUDE, SYSTEM_ID, COMPONENT_ID)
_LOCAL_POSITION_ENCODER = wire.FrameEncoder(wire.LOCAL_POSITION_NED, SYSTEM_ID, COMPONENT_ID)
_ESC_STATUS_ENCODER = wire.FrameEncoder(wire.ESC_STATUS, SYSTEM_ID, COMPONENT_ID)


HEARTBEAT_WALL_PERIOD_S = 1.0
"""Heartbeats go out at least this often on the wall clock (wall s), whatever the simulator's."""
TEXT_IDS = 65535
"""STATUSTEXT ids of chunked texts: 1 to this (0: a text in one message)."""


def statustext_chunks(text: str) -> list[bytes]:
    """``text`` (UTF-8) cut into STATUSTEXT's 50-byte pieces; one empty piece for ""."""
    raw = text.encode("utf-8", errors="replace")
    return [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)] or [b""]


def _hot(ep: Endpoint, encoder: wire.FrameEncoder, encode: Callable[..., Any], *fields: Any) -> Any:
    """A message sent every control period: ``(encoder, payload)`` for :mod:`companion.wire`
    on an unsigned link (the endpoint frames it), else pymavlink's ``encode(*fields)``."""
    if ep.fast_pack and not ep.mav.signing.sign_outgoing:
        return (encoder, encoder.payload(*fields))
    return encode(*fields)


class Telemetry:
    """The messages the server sends about ``sim``, by message id (:attr:`builders`).

    A builder returns None when it has nothing to say (no attitude target yet, no new mixer
    output since the last report on that stream).
    """

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self._snap = Snapshot(-1, None, 0)
        self.builders: dict[int, Callable[[Endpoint], Any]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            mavlink.MAVLINK_MSG_ID_ODOMETRY: self.odometry,
            mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self.actuator_output_status,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            ESC_STATUS_ID: self.esc_status,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }

    def wall_heartbeats(self, endpoints: list[Endpoint], now_s: float) -> None:
        """HEARTBEAT to every endpoint whose last one is a wall period old (``now_s``: wall)."""
        for ep in endpoints:
            due = now_s - ep.last_heartbeat_wall >= HEARTBEAT_WALL_PERIOD_S
            if due and ep.send(self.heartbeat(ep)):
                ep.last_heartbeat_wall = now_s

    def statustext(
        self, endpoints: list[Endpoint], severity: fcm.Severity, text: str, count: int
    ) -> None:
        """STATUSTEXT to every endpoint; long texts go out in MAVLink 2 chunks, their id
        from ``count`` (the messages received so far)."""
        chunks = statustext_chunks(text)
        text_id = 0 if len(chunks) == 1 else (count % TEXT_IDS) + 1
        for ep in endpoints:
            for seq, chunk in enumerate(chunks):
                ep.send(ep.mav.statustext_encode(int(severity), chunk, text_id, seq))

    def send_due(self, endpoints: list[Endpoint]) -> None:
        """Every stream of ``endpoints`` that is due at the simulation's tick, batched."""
        t_us = self.sim.t_us
        builders = self.builders
        for ep in endpoints:
            if not ep.remotes or t_us < ep.next_any_due_us:
                ep.last_batch = []
                continue
            batch = []
            next_due = 1 << 62
            for msg_id, stream in ep.active:
                due = stream.next_due_us
                if due <= t_us:
                    interval = stream.interval_us
                    due += ((t_us - due) // interval + 1) * interval
                    stream.next_due_us = due
                    out = builders[msg_id](ep)
                    if out is not None:
                        batch.append(out)
                        if msg_id == _ID_HEARTBEAT:
                            ep.last_heartbeat_wall = time.monotonic()
                if due < next_due:
                    next_due = due
            ep.send_batch(batch)
            ep.next_any_due_us = next_due

    def snapshot(self) -> Snapshot:
        """Telemetry values at the current tick in MAVLink frames (each computed once)."""
        if self._snap.tick != self.sim.tick:
            self._snap = Snapshot(self.sim.tick, self.sim.measurement(), self.sim.t_us // 1000)
        return self._snap

    def heartbeat(self, ep: Endpoint) -> Any:
        """HEARTBEAT: PX4 quadrotor, its mode, armed flag and state."""
        fc = self.sim.fc
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if fc.mode == fcm.POSCTL:
            base |= (
                mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            )
        else:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if fc.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if fc.in_failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE if fc.armed else mavlink.MAV_STATE_STANDBY
        return ep.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            base,
            fc.mode.custom_mode,
            status,
            3,
        )

    def sys_status(self, ep: Endpoint) -> Any:
        """SYS_STATUS: the sensors present and healthy, the battery."""
        # present, enabled (PX4: every present component), health
        return ep.mav.sys_status_encode(
            SENSORS_PRESENT,
            SENSORS_PRESENT,
            SENSORS_HEALTHY,
            0,
            BATTERY_MV,
            -1,
            -1,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def extended_sys_state(self, ep: Endpoint) -> Any:
        """EXTENDED_SYS_STATE: the landed state."""
        return ep.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.sim.fc.extended_landed_state)
        )

    def attitude(self, ep: Endpoint) -> Any:
        """ATTITUDE (Euler NED/FRD, rates FRD): a wire frame's payload on unsigned links."""
        s = self.snapshot()
        r, p, y = s.euler
        wx, wy, wz = s.rates
        return _hot(ep, _ATTITUDE_ENCODER, ep.mav.attitude_encode, s.t_ms, r, p, y, wx, wy, wz)

    def attitude_quaternion(self, ep: Endpoint) -> Any:
        """ATTITUDE_QUATERNION (NED/FRD)."""
        s = self.snapshot()
        q = s.q
        wx, wy, wz = s.rates
        return ep.mav.attitude_quaternion_encode(
            self.sim.t_us // 1000, q[0], q[1], q[2], q[3], wx, wy, wz
        )

    def local_position_ned(self, ep: Endpoint) -> Any:
        """LOCAL_POSITION_NED: a wire frame's payload on unsigned links."""
        s = self.snapshot()
        x, y, z = s.pos
        vx, vy, vz = s.vel
        encode = ep.mav.local_position_ned_encode
        return _hot(ep, _LOCAL_POSITION_ENCODER, encode, s.t_ms, x, y, z, vx, vy, vz)

    def attitude_target(self, ep: Endpoint) -> Any:
        """ATTITUDE_TARGET: the flight controller's newest attitude target (stamped when an
        offboard setpoint was taken, or now for the attitude loop's); None when it has none."""
        target = self.sim.fc.attitude_target
        if target is None:
            return None
        wx, wy, wz = target.rate_frd_rad_s
        stamp_us = self.sim.t_us if target.stamp_s is None else round(target.stamp_s * 1e6)
        return ep.mav.attitude_target_encode(
            stamp_us // 1000,
            target.type_mask,
            list(target.q_ned_frd),
            wx,
            wy,
            wz,
            target.thrust,
        )

    def home_position(self, ep: Endpoint) -> Any:
        """HOME_POSITION: PX4 SITL's default home, the local origin."""
        return ep.mav.home_position_encode(
            HOME_LAT_DEG_E7,
            HOME_LON_DEG_E7,
            HOME_ALT_MM,
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.sim.t_us,
        )

    def highres_imu(self, ep: Endpoint) -> Any:
        """HIGHRES_IMU: gyro, accelerometer and the barometer of the altitude."""
        s = self.snapshot()
        ax, ay, az = s.acc()
        wx, wy, wz = s.rates
        alt_m = -s.pos[2] + HOME_ALT_MM / 1000.0
        pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588
        fields = (
            0x3F | 0x200 | 0x800 | 0x1000
        )  # accel, gyro, abs pressure, pressure alt, temperature
        return ep.mav.highres_imu_encode(
            self.sim.t_us,
            ax,
            ay,
            az,
            wx,
            wy,
            wz,
            0.0,
            0.0,
            0.0,
            pressure_hpa,
            0.0,
            alt_m,
            25.0,
            fields,
        )

    def odometry(self, ep: Endpoint) -> Any:
        """ODOMETRY: position NED, attitude, velocity and rates in body FRD."""
        s = self.snapshot()
        x, y, z = s.pos
        vx, vy, vz = s.vel_body()
        wx, wy, wz = s.rates
        unknown = [math.nan] + [0.0] * 20
        return ep.mav.odometry_encode(
            self.sim.t_us,
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            x,
            y,
            z,
            s.q,
            vx,
            vy,
            vz,
            wx,
            wy,
            wz,
            unknown,
            unknown,
            0,
            mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
            0,
        )

    def fresh_motor_output(self, ep: Endpoint, msg_id: int, tick: int) -> bool:
        """True once per flight-controller cycle and stream (PX4 sends on a new topic)."""
        if ep.motor_sent_tick.get(msg_id) == tick:
            return False
        ep.motor_sent_tick[msg_id] = tick
        return True

    def motor_pwm_us(self) -> list[float]:
        """The mixer's outputs as PWM pulse widths (us); 0 while disarmed."""
        if not self.sim.fc.armed:
            return [0.0] * 4
        return self.sim.fc.allocator.pwm_for_commands_us(self.sim.motor_command)

    def actuator_output_status(self, ep: Endpoint) -> Any:
        """ACTUATOR_OUTPUT_STATUS (PX4): the mixer's outputs as PWM, once per cycle."""
        # PX4: time_usec = actuator_outputs.timestamp (when the mixer wrote them), the
        # outputs as the output driver's values (PWM us here), active = outputs in use
        t_us = self.sim.motor_command_t_us
        if not self.fresh_motor_output(ep, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, t_us):
            return None
        return ep.mav.actuator_output_status_encode(t_us, 4, self.motor_pwm_us() + [0.0] * 28)

    def servo_output_raw(self, ep: Endpoint) -> Any:
        """SERVO_OUTPUT_RAW (ArduPilot): the mixer's outputs as PWM, once per cycle."""
        # ArduPilot style: uint32 time_usec, uint16 pulse widths, port 0 = servos 1-8
        t_us = self.sim.motor_command_t_us
        if not self.fresh_motor_output(ep, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, t_us):
            return None
        pwm = [round(v) for v in self.motor_pwm_us()]
        return ep.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0, *([0] * 8))

    def esc_status(self, ep: Endpoint) -> Any:
        """ESC_STATUS (PX4): the rotors' speeds in rpm, once per cycle; unsigned links only."""
        # PX4 with ESC telemetry: the rotors' speeds now (int32 rpm), ESCs 1-4 (index 0).
        # Framed by companion.wire (pymavlink here lacks the message), so unsigned links only.
        # Once per mixer cycle (PX4 sends on each new esc_status, which ESC telemetry
        # publishes at most once per output cycle), stamped with when the speeds were read.
        t_us = self.sim.t_us
        if not ep.fast_pack or ep.mav.signing.sign_outgoing:
            return None
        if not self.fresh_motor_output(ep, ESC_STATUS_ID, self.sim.motor_command_t_us):
            return None
        rpm = [round(w / RAD_S_PER_RPM) for w in self.sim.plant.omega_rad_s]
        payload = pack_esc_status(0, t_us, rpm, [ESC_VOLTAGE_V] * 4, [0.0] * 4)
        return (_ESC_STATUS_ENCODER, payload)

    def autopilot_version(self, ep: Endpoint) -> Any:
        """AUTOPILOT_VERSION: capabilities and a PX4 v1.14 version."""
        return ep.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1
        )


class Snapshot:
    """One tick's measurement in MAVLink frames (NED/FRD), converted by :mod:`companion.frames`.

    Attitude, rates, position and velocity are converted at once (every telemetry tick needs
    them); the body-frame velocity and the specific force only when asked for.
    """

    __slots__ = ("_m", "euler", "pos", "q", "rates", "t_ms", "tick", "vel")

    def __init__(self, tick: int, meas: Measurement | None, t_ms: int) -> None:
        self.tick = tick
        self.t_ms = t_ms
        self._m = meas
        if meas is None:
            return
        if type(meas) is FlatMeasurement:
            gx, gy, gz, _, _, _, px, py, pz, vx, vy, vz, qw, qx, qy, qz = meas.flat
        else:
            gx, gy, gz = meas.gyro_flu_rad_s.tolist()
            px, py, pz = meas.pos_nwu_m.tolist()
            vx, vy, vz = meas.vel_nwu_m_s.tolist()
            qw, qx, qy, qz = meas.quat_nwu_flu.tolist()
        sw, sx, sy, sz = _QUAT_SIGN
        q = [qw * sw, qx * sx, qy * sy, qz * sz]
        self.q = q
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self.euler = frames.euler_from_unit_quat(q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        rx, ry, rz = _FRD_SIGN
        self.rates = [gx * rx, gy * ry, gz * rz]
        nx, ny, nz = _NED_SIGN
        self.pos = [px * nx, py * ny, pz * nz]
        self.vel = [vx * nx, vy * ny, vz * nz]

    def vel_body(self) -> list[float]:
        """Velocity in body FRD axes, m/s."""
        rot_flu = frames.rotation_from_quat(self._m.quat_nwu_flu)
        return frames.flu_to_frd(rot_flu.T @ self._m.vel_nwu_m_s).tolist()

    def acc(self) -> list[float]:
        """Specific force FRD, m/s^2."""
        return frames.flu_to_frd(self._m.accel_flu_m_s2).tolist()

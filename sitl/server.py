"""The SITL's MAVLink shell: a simulated PX4 quadrotor answering on UDP.

:class:`Simulation` (pure, no I/O) puts the plant, wind, sensors and the flight controller of
:mod:`sitl.fc` on one integer tick clock. :class:`MavlinkServer` (the shell) owns the
sockets and the clocks: it decodes MAVLink 2 from every endpoint, turns messages into flight
controller calls, advances the simulation in real time (deadline scheduler, speed factor) or
in lock-step (one control period per setpoint received) and sends the telemetry that is due,
stamped with the simulator's clock.

Frames: the simulation is in the paper's NWU/FLU; everything on the wire is NED/FRD,
converted with :mod:`companion.frames` only.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from struct import error as struct_error
from typing import Any, TextIO

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion import frames, wire
from companion.esc_status import ESC_STATUS_ID, pack_esc_status
from companion.signing import LinkSigning, SigningCounters
from companion.vehicle import Vehicle
from sitl import fc as fcm
from sitl.errors import ServerError
from sitl.fc import FlightController, FlightMode, Reply, Result, Severity
from sitl.plant import Plant
from sitl.sensors import FlatMeasurement, Measurement, SensorConfig, Sensors
from sitl.wind import Wind, WindConfig

SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
DEFAULT_FC_RATE_HZ = 250.0
"""The flight controller's loop rate: PX4 runs its rate loop at the gyro rate, which is
250 Hz in PX4's own lock-step simulation."""
DEFAULT_LOCKSTEP_RATE_HZ = 250.0
DEFAULT_LOCKSTEP_TIMEOUT_S = 1.0
HEARTBEAT_WALL_PERIOD_S = 1.0
MAX_CATCH_UP_S = 0.25
"""Real time: a lag behind the wall clock beyond this is dropped (counted), not caught up."""
MIN_WAKE_PERIOD_S = 0.001
SELECT_MAX_S = 0.2
LOG_INTERVAL_S = 1.0
"""Rate limit of repeated log lines and STATUSTEXTs of one kind (wall seconds)."""
STATUSTEXT_LEN = 50
MAX_DATAGRAM = 65535
BATCH_BYTES = 1200
"""Telemetry due at one tick shares datagrams up to this size (PX4 also packs its UDP sends)."""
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

FORWARDED_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT,
        mavlink.MAVLINK_MSG_ID_DEBUG,
        mavlink.MAVLINK_MSG_ID_DEBUG_VECT,
        mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
        mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    }
)
"""Messages another component (the companion) sends that are passed on, frame as received, to
every other endpoint with a peer, as PX4 does with MAVLink forwarding on (MAV_x_FORWARD): a
ground station on 14550 sees the companion's reports. Only reports: forwarding heartbeats
or commands would let one client see another as a vehicle."""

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

ENDPOINT_KINDS = ("udpin", "udpout")
MAX_UDP_PARTNERS = 4
"""A udpin endpoint answers at most this many peers at once."""
PARTNER_TIMEOUT_S = 10.0
"""A udpin partner silent for this long (wall seconds) gives its place up (a restarted client
on a new port can join again)."""
INT32_MAX = 2**31 - 1
"""MESSAGE_INTERVAL.interval_us is an int32: longer intervals cannot be reported."""
TIMESYNC_HAS_TARGET = "target_system" in mavlink.MAVLink_timesync_message.fieldnames
"""pymavlink >= 2.4.4x's TIMESYNC carries target ids (timesync_encode takes 4 arguments)."""
SIGNATURE_ERROR = "Invalid signature"
"""pymavlink's MAVError text for a frame its signing check refused."""
_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_COMMAND_IDS = frozenset({mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT})
_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
# the frame conversions of companion.frames are per-axis sign flips: taken from it once so the
# per-tick telemetry converts plain floats (bit for bit what the ndarray functions give)
_NED_SIGN = tuple(frames.nwu_to_ned(np.ones(3)).tolist())
_FRD_SIGN = tuple(frames.flu_to_frd(np.ones(3)).tolist())
_QUAT_SIGN = tuple(frames.quat_nwu_flu_to_ned_frd(np.ones(4)).tolist())
_ATTITUDE_STRUCT = wire.ATTITUDE.struct
_LOCAL_POSITION_STRUCT = wire.LOCAL_POSITION_NED.struct
_ATTITUDE_ENCODER = wire.FrameEncoder(wire.ATTITUDE, SYSTEM_ID, COMPONENT_ID)
_LOCAL_POSITION_ENCODER = wire.FrameEncoder(wire.LOCAL_POSITION_NED, SYSTEM_ID, COMPONENT_ID)
_ESC_STATUS_ENCODER = wire.FrameEncoder(wire.ESC_STATUS, SYSTEM_ID, COMPONENT_ID)
_SETPOINT_LAYOUTS = {m.id: m for m in (wire.HIL_ACTUATOR_CONTROLS, wire.SET_ATTITUDE_TARGET)}


# ---------------------------------------------------------------- the simulation (pure)


class Simulation:
    """Plant, wind, sensors and flight controller on one tick clock; no I/O.

    One tick is one physics step (1 / physics_rate_hz). The flight controller runs every
    ``fc_every`` ticks on a fresh measurement, and its motor command is held in between.

    Args:
        vehicle: the truth vehicle; the flight controller is configured from it too.
        physics_rate_hz: plant integration rate.
        fc_rate_hz: flight-controller loop rate (rounded to a whole number of ticks).
        wind_config: mean wind and turbulence; None (or still air) for no wind model.
        sensor_config: sensor noise; None for the realistic default.
        seed: seeds every random stream (wind, each sensor) through one Generator.
        start_airborne: start hovering at ``start_altitude_m``, armed, in Hold.
        fc_params: flight-controller parameter overrides.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        physics_rate_hz: float = 1000.0,
        fc_rate_hz: float = DEFAULT_FC_RATE_HZ,
        wind_config: WindConfig | None = None,
        sensor_config: SensorConfig | None = None,
        seed: int = 0,
        start_airborne: bool = False,
        start_altitude_m: float = 2.0,
        fc_params: dict[str, float] | None = None,
    ) -> None:
        if not (math.isfinite(fc_rate_hz) and fc_rate_hz > 0.0):
            raise ServerError(f"fc_rate_hz must be finite and > 0, got {fc_rate_hz}")
        root = np.random.default_rng(seed)
        wind_rng, sensor_rng = root.spawn(2)
        wind = None
        if wind_config is not None and (
            wind_config.turbulent or wind_config.friction_velocity_m_s > 0.0
        ):
            wind = Wind(wind_config, wind_rng)
        self.vehicle = vehicle
        self.plant = Plant(vehicle, wind, physics_rate_hz)
        self.sensors = Sensors(
            sensor_config if sensor_config is not None else SensorConfig(), sensor_rng
        )
        self.fc = FlightController(vehicle, fc_params)
        self.physics_rate_hz = float(physics_rate_hz)
        self.fc_every = max(1, round(self.physics_rate_hz / fc_rate_hz))
        self.tick = 0
        self._us_per_tick = 1e6 / self.physics_rate_hz
        self._meas: Measurement | None = None
        self._meas_tick = -1
        self._cmd: list[float] = [0.0] * 4
        self._cmd_tick = 0
        if start_airborne:
            if not (math.isfinite(start_altitude_m) and start_altitude_m > 0.0):
                raise ServerError(f"start altitude must be > 0 m, got {start_altitude_m}")
            self.plant.reset((0.0, 0.0, float(start_altitude_m)), hovering=True)
            self.fc.start_airborne(0.0)

    @property
    def t_s(self) -> float:
        """Simulated time, s since boot."""
        return self.tick / self.physics_rate_hz

    @property
    def t_us(self) -> int:
        """Simulated time, whole microseconds since boot."""
        return round(self.tick * self._us_per_tick)

    def ticks_for(self, duration_s: float) -> int:
        """Whole physics ticks in ``duration_s`` (at least 1)."""
        return max(1, round(duration_s * self.physics_rate_hz))

    def measurement(self) -> Measurement:
        """The sensors' sample at the current tick (drawn once per tick, then reused)."""
        if self._meas_tick != self.tick or self._meas is None:
            # the plant's state read in place, stamped with the exact tick clock
            self._meas = self.sensors.measure_plant_flat(
                self.plant, self.tick / self.physics_rate_hz
            )
            self._meas_tick = self.tick
        return self._meas

    def advance(self, ticks: int) -> None:
        """Run ``ticks`` physics steps, with a flight-controller cycle every ``fc_every``.

        The plant runs the steps between two controller cycles in one call (the motor
        command is held over them), the same numbers as stepping it tick by tick.
        """
        plant_steps = self.plant.advance_steps
        fc = self.fc
        every = self.fc_every
        rate = self.physics_rate_hz
        tick = self.tick
        end = tick + ticks
        while tick < end:
            phase = tick % every
            if phase == 0:
                self.tick = tick
                self._cmd = fc.update(tick / rate, self.measurement())
                self._cmd_tick = tick
            n = min(end - tick, every - phase)
            plant_steps(n, self._cmd, fc.armed)
            tick += n
        self.tick = tick

    @property
    def motor_command(self) -> list[float]:
        """The normalised motor command the plant is getting now."""
        return self._cmd

    @property
    def motor_command_t_us(self) -> int:
        """When the mixer wrote :attr:`motor_command` (its flight-controller cycle), us since
        boot: what PX4 stamps actuator_outputs with."""
        return round(self._cmd_tick * self._us_per_tick)


# ---------------------------------------------------------------- endpoints


@dataclass(frozen=True)
class EndpointSpec:
    """``udpin:HOST:PORT`` (listen, answer the peers that sent valid frames) or
    ``udpout:HOST:PORT`` (push)."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> EndpointSpec:
    """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``; :class:`ServerError` says what is wrong."""
    parts = str(text).split(":")
    if len(parts) != 3 or parts[0] not in ENDPOINT_KINDS:
        raise ServerError(f"endpoint {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError as exc:
        raise ServerError(f"endpoint {text!r}: port {port_text!r} is not a number") from exc
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise ServerError(f"endpoint {text!r}: port out of range")
    if not host:
        raise ServerError(f"endpoint {text!r}: empty host")
    return EndpointSpec(kind, host, port)


class _Stream:
    __slots__ = ("interval_us", "next_due_us")

    def __init__(self, interval_us: int) -> None:
        self.interval_us = interval_us
        self.next_due_us = 0


Address = tuple[str, int]
"""A UDP peer: (host, port)."""

_SEQ_MASK = 0xFF
"""MAVLink sequence numbers wrap at 256."""


class _Endpoint:
    """One UDP socket with its own MAVLink sequence, peers and telemetry rates.

    A udpout endpoint sends to its one fixed address. A udpin endpoint answers its partners:
    the first peers (at most :data:`MAX_UDP_PARTNERS`) whose frames passed every check
    (CRC, signature, trusted system id), each until it falls silent for
    :data:`PARTNER_TIMEOUT_S`. A packet from another address never takes their place; PX4
    likewise keeps the first partner address of a UDP link.
    """

    def __init__(self, spec: EndpointSpec) -> None:
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        # partner address -> wall time of its last valid frame (udpin only)
        self.partners: dict[Address, float] = {}
        self.remotes: list[Address] = []
        try:
            if spec.kind == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((spec.host, spec.port))
            else:
                self.sock.bind(("0.0.0.0", 0))
                self.remotes = [(socket.gethostbyname(spec.host), spec.port)]
        except OSError as exc:
            self.sock.close()
            raise ServerError(f"endpoint {spec}: {exc.strerror or exc}") from exc
        self.mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        # companion.wire's framing applies (MAVLink 2; signing is checked again per frame)
        self.fast_pack = wire.can_frame_fast(self.mav)
        self.parser = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        self.streams: dict[int, _Stream] = {}
        for msg_id, hz in DEFAULT_RATES_HZ.items():
            self.streams[msg_id] = _Stream(round(1e6 / hz) if hz > 0 else 0)
        self.next_any_due_us = 0
        # the flight-controller cycle (tick) each motor-output stream last reported
        self.motor_sent_tick: dict[int, int] = {}
        self.active: list[tuple[int, _Stream]] = []
        self.recompute_next_due()
        self.last_heartbeat_wall = -math.inf
        self.sent = 0
        self.send_errors = 0

    @property
    def local_address(self) -> Address:
        """The bound (host, port) of the socket."""
        host, port = self.sock.getsockname()[:2]
        return host, port

    def describe(self) -> str:
        """``kind:host:port`` with the port actually bound."""
        if self.spec.kind == "udpin":
            host, port = self.local_address
            return f"udpin:{host}:{port}"
        return str(self.spec)

    def admit(self, addr: Address, now: float) -> bool:
        """Note a valid frame from ``addr``; True if ``addr`` is (now) answered here."""
        if self.spec.kind != "udpin":
            return True
        partners = self.partners
        if addr in partners:
            partners[addr] = now
            return True
        for old, seen in list(partners.items()):
            if now - seen > PARTNER_TIMEOUT_S:
                del partners[old]
        if len(partners) >= MAX_UDP_PARTNERS:
            self.remotes = list(partners)
            return False
        partners[addr] = now
        self.remotes = list(partners)
        return True

    def send(self, msg: mavlink.MAVLink_message) -> bool:
        if not self.remotes:
            return False
        packed = self.pack(msg)
        ok = False
        for remote in self.remotes:
            ok = self.send_to(packed, remote) or ok
        if ok:
            self.sent += 1
        return ok

    def reply(self, addr: Address, msg: mavlink.MAVLink_message) -> bool:
        """``msg`` to the peer at ``addr`` only (an answer to what it asked)."""
        if self.send_to(self.pack(msg), addr):
            self.sent += 1
            return True
        return False

    def send_to(self, packed: bytes, remote: Address) -> bool:
        """One datagram to ``remote``; a send error is counted, not raised."""
        try:
            self.sock.sendto(packed, remote)
        except OSError:
            self.send_errors += 1
            return False
        return True

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """``msg`` framed with this endpoint's next sequence number (and signature)."""
        packed = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & _SEQ_MASK
        return packed

    def send_batch(
        self, msgs: list[mavlink.MAVLink_message | tuple[wire.FrameEncoder, bytes]]
    ) -> None:
        """Send several messages, packed into as few datagrams as :data:`BATCH_BYTES` allows."""
        if not self.remotes or not msgs:
            return
        buf = bytearray()
        mav = self.mav
        for msg in msgs:
            # the hot telemetry comes as (encoder, payload) for companion.wire, the rest as
            # pymavlink messages; both are framed here so sequence numbers follow the order sent
            packed = msg[0].frame_payload(mav.seq, msg[1]) if type(msg) is tuple else msg.pack(mav)
            mav.seq = (mav.seq + 1) & _SEQ_MASK
            if buf and len(buf) + len(packed) > BATCH_BYTES:
                self.send_bytes(bytes(buf))
                buf = bytearray()
            buf += packed
            self.sent += 1
        self.send_bytes(bytes(buf))

    def send_bytes(self, data: bytes) -> None:
        """Send packed frames to every partner."""
        for remote in self.remotes:
            self.send_to(data, remote)

    def recompute_next_due(self) -> None:
        self.active = [(i, s) for i, s in self.streams.items() if s.interval_us > 0]
        self.next_any_due_us = min((s.next_due_us for _, s in self.active), default=1 << 62)


# ---------------------------------------------------------------- rate-limited reporting


class _Reporter:
    """Log lines on stderr, at most one per kind per :data:`LOG_INTERVAL_S` (wall clock)."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def allow(self, kind: str) -> bool:
        now = time.monotonic()
        if now - self._last.get(kind, -math.inf) < LOG_INTERVAL_S:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return False
        self._last[kind] = now
        return True

    def log(self, kind: str, text: str, *, limited: bool = True) -> bool:
        """Print ``text`` unless a line of this ``kind`` went out less than a second ago."""
        if limited and not self.allow(kind):
            return False
        extra = self._suppressed.pop(kind, 0)
        suffix = f" ({extra} similar suppressed)" if extra else ""
        print(f"sitl: {text}{suffix}", file=self.out, flush=True)
        return True


# ---------------------------------------------------------------- the real-time clock


class RealtimeClock:
    """Deadline scheduler mapping the wall clock to physics ticks (with a speed factor).

    The sim time follows ``tick0 + (now - wall0) * ticks_per_wall_s``; the loop wakes at
    deadlines every ``period_s`` (computed from the start, never accumulated). A wake-up that
    misses a whole period counts an overrun; a lag beyond :data:`MAX_CATCH_UP_S` is dropped
    (the clock re-anchors) and counted as well.
    """

    def __init__(self, ticks_per_wall_s: float, period_s: float) -> None:
        self.rate = float(ticks_per_wall_s)
        self.period_s = max(float(period_s), MIN_WAKE_PERIOD_S)
        self.max_lag_ticks = max(1, round(MAX_CATCH_UP_S * self.rate))
        self.overruns = 0
        self.resyncs = 0
        self.wall0 = 0.0
        self.tick0 = 0
        self.next_deadline = 0.0

    def start(self, now: float, tick: int) -> None:
        """Anchor the sim clock at ``tick`` to the wall time ``now``."""
        self.wall0 = now
        self.tick0 = tick
        self.next_deadline = now + self.period_s

    def ticks_due(self, now: float, tick: int) -> int:
        """Physics ticks to run now (0 before the next deadline); moves the deadline on."""
        if now < self.next_deadline:
            return 0
        if now - self.next_deadline > self.period_s:
            self.overruns += 1
        target = self.tick0 + math.floor((now - self.wall0) * self.rate)
        due = target - tick
        if due > self.max_lag_ticks:
            self.resyncs += 1
            due = self.max_lag_ticks
            self.wall0 = now
            self.tick0 = tick + due
        k = math.floor((now - self.wall0) / self.period_s) + 1
        self.next_deadline = self.wall0 + k * self.period_s
        return max(0, due)


# ---------------------------------------------------------------- the server


@dataclass(frozen=True)
class ServerConfig:
    """How the server runs.

    Attributes:
        endpoints: where to speak MAVLink (at least one).
        lockstep: advance one control period per setpoint received instead of real time.
        lockstep_rate_hz: control rate of the lock-step (period = 1 / rate).
        lockstep_timeout_s: wall seconds without a setpoint, while armed, after which the
            lock-step free-runs in real time (so the failsafe plays out); setpoints resume it.
        speed: real-time speed factor (2 = twice as fast as the wall clock).
        duration_s: stop after this much simulated time (None: run until stopped).
        trusted_sysids: the only system ids whose commands, parameters and setpoints are
            obeyed (and who become udpin partners); empty: any, as PX4.
        signing_key: the 32-byte MAVLink 2 signing secret; every frame out is signed and
            every frame in must be validly signed (see :mod:`companion.signing`).
    """

    endpoints: tuple[EndpointSpec, ...]
    lockstep: bool = False
    lockstep_rate_hz: float = DEFAULT_LOCKSTEP_RATE_HZ
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    speed: float = 1.0
    duration_s: float | None = None
    trusted_sysids: frozenset[int] = frozenset()
    signing_key: bytes | None = None

    def __post_init__(self) -> None:
        if not self.endpoints:
            raise ServerError("at least one --mavlink endpoint is needed")
        for sysid in self.trusted_sysids:
            # the vehicle's own id is allowed: a companion computer shares it (PX4's
            # convention), only component 1 (the autopilot) is the vehicle itself
            if not 1 <= sysid <= 255:
                raise ServerError(f"trusted system id must be 1..255, got {sysid}")
        for name in ("lockstep_rate_hz", "lockstep_timeout_s", "speed"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ServerError(f"{name} must be finite and > 0, got {value}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0.0
        ):
            raise ServerError(f"duration_s must be finite and > 0, got {self.duration_s}")


@dataclass
class ServerStats:
    """Counters of one run (printed at exit).

    ``untrusted``: frames from a system id not in ``--trust-sysid``, refused;
    ``foreign_peers``: valid frames from an address a full udpin endpoint does not answer;
    ``handler_errors``: frames a handler could not process (always a defect: the fuzz tests
    expect 0); ``signing``: signed frames accepted and frames rejected by kind.
    """

    datagrams: int = 0
    messages: int = 0
    bad_frames: int = 0
    garbage_bytes: int = 0
    unknown_messages: int = 0
    forwarded: int = 0
    wrong_target: int = 0
    setpoints: int = 0
    rejected_setpoints: int = 0
    rejected_commands: int = 0
    rejected_params: int = 0
    untrusted: int = 0
    foreign_peers: int = 0
    handler_errors: int = 0
    lockstep_steps: int = 0
    free_run_episodes: int = 0
    signing: SigningCounters = field(default_factory=SigningCounters)

    def as_dict(self) -> dict[str, Any]:
        """Every counter, for a JSON report."""
        out: dict[str, Any] = {k: v for k, v in vars(self).items() if k != "signing"}
        out["signing"] = self.signing.as_dict()
        return out


class MavlinkServer:
    """The SITL's MAVLink server (see the module docstring).

    Typical use: ``server = MavlinkServer(sim, config); server.open(); server.run()``;
    :meth:`stop` may be called from another thread (tests run the server in a thread).
    """

    def __init__(self, sim: Simulation, config: ServerConfig, log: TextIO | None = None) -> None:
        self.sim = sim
        self.config = config
        self.reporter = _Reporter(log if log is not None else sys.stderr)
        self.stats = ServerStats()
        self._trusted = config.trusted_sysids
        self._signing: LinkSigning | None = None
        if config.signing_key is not None:
            self._signing = LinkSigning(config.signing_key)
            self.stats.signing = self._signing.counters
        self.endpoints: list[_Endpoint] = []
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self.period_ticks = sim.ticks_for(1.0 / config.lockstep_rate_hz)
        self.clock = RealtimeClock(
            sim.physics_rate_hz * config.speed,
            self.period_ticks / sim.physics_rate_hz / config.speed,
        )
        self._free_running = False
        self._last_setpoint_wall = time.monotonic()
        self._duration_ticks = (
            None if config.duration_s is None else sim.ticks_for(config.duration_s)
        )
        self.finished = False
        self._snap = _Snapshot(-1, None, 0)
        self._handlers: dict[int, Callable[[_Endpoint, Any, Address], None]] = {
            mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS: self._on_actuator_controls,
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_ignore,
        }
        self._builders: dict[int, Callable[[_Endpoint], Any]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            mavlink.MAVLINK_MSG_ID_ODOMETRY: self._odometry,
            mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            ESC_STATUS_ID: self._esc_status,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    # ------------------------------------------------------------ life cycle

    def open(self) -> list[str]:
        """Bind every endpoint; returns their descriptions with the ports actually bound."""
        try:
            for spec in self.config.endpoints:
                self.endpoints.append(_Endpoint(spec))
        except ServerError:
            self.close()
            raise
        if self._signing is not None:
            now = time.time()
            for link_id, ep in enumerate(self.endpoints):
                # ep.mav signs what goes out, ep.parser checks what comes in
                self._signing.attach(ep.mav, link_id=link_id, unix_time_s=now)
                self._signing.attach(
                    ep.parser, link_id=link_id, unix_time_s=now, sign_outgoing=False
                )
                ep.fast_pack = False
        if not self._trusted:
            self.reporter.log(
                "trust",
                "warning: no --trust-sysid given: commands, parameters and setpoints from any "
                "system id are obeyed (as PX4 does)",
                limited=False,
            )
        return [ep.describe() for ep in self.endpoints]

    def close(self) -> None:
        """Close every socket."""
        for ep in self.endpoints:
            ep.sock.close()
        self.endpoints = []
        self._wake_r.close()
        self._wake_w.close()

    def stop(self) -> None:
        """Ask :meth:`run` to return (thread-safe)."""
        self._stop = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    @property
    def ready_line(self) -> str:
        """The line ``sitl serve`` prints once the sockets are bound."""
        mode = (
            f"lockstep {self.config.lockstep_rate_hz:g} Hz"
            if self.config.lockstep
            else f"realtime x{self.config.speed:g}"
        )
        eps = " ".join(ep.describe() for ep in self.endpoints)
        return f"sitl: ready {eps} ({mode}, physics {self.sim.physics_rate_hz:g} Hz)"

    def run(self) -> int:
        """Serve until :meth:`stop` or the configured duration; returns the exit status 0."""
        if not self.endpoints:
            self.open()
        now = time.monotonic()
        self.clock.start(now, self.sim.tick)
        self._last_setpoint_wall = now
        self._send_due_telemetry()
        poller = select.poll()
        by_fd: dict[int, _Endpoint | None] = {self._wake_r.fileno(): None}
        for ep in self.endpoints:
            by_fd[ep.sock.fileno()] = ep
        for fd in by_fd:
            poller.register(fd, select.POLLIN)
        while not self._stop and not self.finished:
            now = time.monotonic()
            if self._realtime_active(now):
                due = self.clock.ticks_due(now, self.sim.tick)
                if due:
                    self._catch_up(due)
                timeout = self.clock.next_deadline - time.monotonic()
            else:
                timeout = SELECT_MAX_S
                if self.sim.fc.armed:
                    timeout = self._last_setpoint_wall + self.config.lockstep_timeout_s - now
            self._wall_heartbeats(now)
            timeout = min(max(timeout, 0.0), SELECT_MAX_S)
            try:
                events = poller.poll(timeout * 1000.0)
            except InterruptedError:
                continue
            for fd, _ in events:
                ep = by_fd[fd]
                if ep is None:
                    self._drain_wake()
                else:
                    self._receive(ep)
        return 0

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(64):
                pass
        except (BlockingIOError, OSError):
            pass

    def _realtime_active(self, now: float) -> bool:
        if not self.config.lockstep:
            return True
        if self._free_running:
            if not (self.sim.fc.armed or self.sim.fc.landed_state != fcm.LandedState.ON_GROUND):
                self._free_running = False
                self.reporter.log(
                    "lockstep", "lock-step: vehicle disarmed, clock frozen", limited=False
                )
            return self._free_running
        if self.sim.fc.armed and now - self._last_setpoint_wall > self.config.lockstep_timeout_s:
            self._free_running = True
            self.stats.free_run_episodes += 1
            self.clock.start(now, self.sim.tick)
            self.reporter.log(
                "lockstep",
                f"lock-step: no setpoint for {self.config.lockstep_timeout_s:g} s while armed, "
                "running in real time",
                limited=False,
            )
            return True
        return False

    def _advance(self, ticks: int) -> None:
        if self._duration_ticks is not None:
            ticks = min(ticks, self._duration_ticks - self.sim.tick)
        if ticks > 0:
            self.sim.advance(ticks)
        self._send_due_telemetry()
        if self._duration_ticks is not None and self.sim.tick >= self._duration_ticks:
            self.finished = True

    def _catch_up(self, ticks: int) -> None:
        """:meth:`_advance` for the real-time clock, in steps that end where telemetry falls
        due: after a late wake-up the messages still carry the simulator time they were due
        at, not the catch-up's end."""
        sim = self.sim
        us_per_tick = 1e6 / sim.physics_rate_hz
        end = sim.tick + ticks
        while sim.tick < end and not self.finished:
            next_due_us = min(
                (ep.next_any_due_us for ep in self.endpoints if ep.remotes),
                default=1 << 62,
            )
            to_due = math.ceil((next_due_us - sim.t_us) / us_per_tick - 1e-9)
            self._advance(max(1, min(end - sim.tick, to_due)))

    # ------------------------------------------------------------ receiving

    def _receive(self, ep: _Endpoint) -> None:
        while True:
            try:
                data, addr = ep.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # e.g. ICMP port unreachable reported on a later receive: keep serving
                self.reporter.log("recv", f"{ep.describe()}: receive error: {exc}")
                return
            self.stats.datagrams += 1
            self._handle_datagram(ep, data, addr[:2])
            if self._stop or self.finished or self.config.lockstep:
                # lock-step: back to poll (level-triggered) rather than a receive that
                # would almost always find the socket empty while the client thinks
                return

    def _handle_datagram(self, ep: _Endpoint, data: bytes, addr: Address) -> None:
        # the lock-step's usual datagram is one setpoint frame: decoded without a copy (never
        # with signing on: the fast decoder does not check signatures)
        signed = self._signing is not None
        fast = None if signed else wire.decode_frame(data, _SETPOINT_LAYOUTS)
        if fast is not None and self._fast_setpoint(ep, addr, fast):
            return
        frames_in, garbage = wire.split_frames(data)
        if garbage:
            self.stats.garbage_bytes += garbage
            self.reporter.log(
                "garbage", f"{garbage} bytes of non-MAVLink data from {addr[0]}:{addr[1]} dropped"
            )
        for frame in frames_in:
            fast = None if signed else wire.decode_frame(frame, _SETPOINT_LAYOUTS)
            if fast is not None and self._fast_setpoint(ep, addr, fast):
                continue
            msg = self._decode(ep, frame, addr)
            if msg is None:
                continue
            if msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == COMPONENT_ID:
                continue  # our own traffic looped back
            if not self._accept_source(ep, addr, msg.get_srcSystem(), msg.get_type()):
                if msg.get_msgId() in _COMMAND_IDS and self._addressed_to_us(msg):
                    self._deny_untrusted_command(ep, addr, msg)
                continue
            if msg.get_msgId() in FORWARDED_IDS:
                self._forward(ep, frame)
            handler = self._handlers.get(msg.get_msgId())
            if handler is None:
                continue
            try:
                handler(ep, msg, addr)
            except (struct_error, ValueError, TypeError, OverflowError, IndexError) as exc:
                # a defect, not an input error: counted (the fuzz tests expect none) and the
                # server keeps serving
                self.stats.handler_errors += 1
                self.reporter.log(
                    "handler", f"{msg.get_type()} from {addr[0]}:{addr[1]} not handled: {exc!r}"
                )

    def _forward(self, source: _Endpoint, frame: bytes) -> None:
        for ep in self.endpoints:
            if ep is not source and ep.remotes:
                ep.send_bytes(frame)
                self.stats.forwarded += 1

    def _decode(self, ep: _Endpoint, frame: bytearray, addr: Address) -> Any:
        """The message in ``frame``, or None (bad, unsigned or unknown: counted and logged)."""
        try:
            msg = ep.parser.decode(frame)
        except mavlink.MAVError as exc:
            if str(exc) == SIGNATURE_ERROR:
                # counted by kind in stats.signing
                self.reporter.log(
                    "signing", f"frame from {addr[0]}:{addr[1]} dropped: {self._signing_kinds()}"
                )
                return None
            self.stats.bad_frames += 1
            self.reporter.log("bad-frame", f"bad frame from {addr[0]}:{addr[1]} dropped: {exc}")
            return None
        except (struct_error, ValueError, TypeError, IndexError, UnicodeDecodeError) as exc:
            self.stats.bad_frames += 1
            self.reporter.log(
                "bad-frame", f"undecodable frame from {addr[0]}:{addr[1]} dropped: {exc!r}"
            )
            return None
        self.stats.messages += 1
        if isinstance(msg, mavlink.MAVLink_unknown):
            self.stats.unknown_messages += 1
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16) if frame[0] == 0xFD else frame[5]
            self.reporter.log(
                "unknown", f"unknown message id {msg_id} from {addr[0]}:{addr[1]} ignored"
            )
            return None
        return msg

    def _signing_kinds(self) -> str:
        c = self.stats.signing
        return (
            f"unsigned or wrongly signed (so far {c.unsigned} unsigned, "
            f"{c.bad_signature} bad signatures, {c.replay} replays)"
        )

    def _accept_source(self, ep: _Endpoint, addr: Address, src_system: int, what: str) -> bool:
        """True for a frame from a trusted system id; its sender becomes a partner if room."""
        if self._trusted and src_system not in self._trusted:
            self.stats.untrusted += 1
            self.reporter.log(
                "untrusted",
                f"{what} from untrusted system {src_system} ({addr[0]}:{addr[1]}) refused",
            )
            return False
        if not ep.admit(addr, time.monotonic()):
            self.stats.foreign_peers += 1
            self.reporter.log(
                "peers",
                f"{what} from {addr[0]}:{addr[1]} ignored: {ep.describe()} already answers "
                f"{len(ep.partners)} peers",
            )
            return False
        return True

    def _deny_untrusted_command(self, ep: _Endpoint, addr: Address, msg: Any) -> None:
        self.stats.rejected_commands += 1
        ack = ep.mav.command_ack_encode(
            msg.command,
            int(Result.DENIED),
            0,
            0,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        ep.reply(addr, ack)

    def _fast_setpoint(
        self, ep: _Endpoint, addr: Address, decoded: tuple[wire.MessageLayout, int, int, tuple]
    ) -> bool:
        """Apply a setpoint :func:`companion.wire.decode_frame` decoded; False: not handled
        here (looped back, addressed elsewhere), the full parser's path takes it."""
        layout, src_system, src_component, f = decoded
        if src_system == SYSTEM_ID and src_component == COMPONENT_ID:
            return False
        if layout is wire.HIL_ACTUATOR_CONTROLS:
            # (time_usec, flags, controls x16, mode)
            self.stats.messages += 1
            if not self._accept_source(ep, addr, src_system, "HIL_ACTUATOR_CONTROLS"):
                return True
            armed_flag = bool(f[18] & _SAFETY_ARMED)
            reply = self.sim.fc.actuator_setpoint(self.sim.t_s, f[2:18], armed_flag)
        else:
            # (time_boot_ms, q x4, roll, pitch, yaw rate, thrust, target sys, comp, type mask)
            if f[9] not in (0, SYSTEM_ID) or f[10] not in (0, COMPONENT_ID):
                return False
            self.stats.messages += 1
            if not self._accept_source(ep, addr, src_system, "SET_ATTITUDE_TARGET"):
                return True
            reply = self.sim.fc.attitude_setpoint(self.sim.t_s, f[1:5], f[5:8], f[8], f[11])
        self._setpoint_done(reply)
        return True

    def _addressed_to_us(self, msg: Any) -> bool:
        ok = msg.target_system in (0, SYSTEM_ID) and msg.target_component in (0, COMPONENT_ID)
        if not ok:
            self.stats.wrong_target += 1
            self.reporter.log(
                "target",
                f"{msg.get_type()} for {msg.target_system}/{msg.target_component} ignored "
                f"(this vehicle is {SYSTEM_ID}/{COMPONENT_ID})",
            )
        return ok

    # ------------------------------------------------------------ setpoints

    def _setpoint_done(self, reply: Reply) -> None:
        self.stats.setpoints += 1
        if reply is not fcm.ACCEPTED and not reply.accepted:
            self.stats.rejected_setpoints += 1
            if self.reporter.log("setpoint", reply.reason):
                self._statustext(Severity.WARNING, reply.reason)
        if self.config.lockstep:
            self._last_setpoint_wall = time.monotonic()
            if self._free_running:
                self._free_running = False
                self.reporter.log(
                    "lockstep", "lock-step: setpoints back, lock-step resumed", limited=False
                )
            self.stats.lockstep_steps += 1
            self._advance(self.period_ticks)
        else:
            self._flush_events()

    def _on_actuator_controls(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        armed_flag = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        reply = self.sim.fc.actuator_setpoint(self.sim.t_s, msg.controls, armed_flag)
        self._setpoint_done(reply)

    def _on_set_attitude_target(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        reply = self.sim.fc.attitude_setpoint(
            self.sim.t_s,
            msg.q,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust,
            msg.type_mask,
        )
        self._setpoint_done(reply)

    # ------------------------------------------------------------ commands

    def _on_command_long(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        params = (
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
        )
        self._command(ep, msg, addr, msg.command, params)

    def _on_command_int(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(ep, msg, addr, msg.command, params)

    def _command(
        self, ep: _Endpoint, msg: Any, addr: Address, command: int, p: tuple[float, ...]
    ) -> None:
        followups: list[Any] = []
        reply = self._execute(ep, command, p, followups)
        if not reply.accepted:
            self.stats.rejected_commands += 1
        ep.reply(
            addr,
            ep.mav.command_ack_encode(
                command,
                int(reply.result),
                0,
                0,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
            ),
        )
        # a command answered "no" is always ACKed; its log line and STATUSTEXT are
        # rate-limited per command so a flood of bad commands cannot flood the link
        if not reply.accepted and reply.reason and self.reporter.allow(f"command-{command}"):
            self.reporter.log(
                f"command-{command}",
                f"command {command} {reply.result.name}: {reply.reason}",
                limited=False,
            )
            if reply.result != Result.UNSUPPORTED:
                severity = Severity.ERROR if reply.result == Result.DENIED else Severity.WARNING
                self._statustext(severity, reply.reason)
        for m in followups:
            ep.reply(addr, m)
        self._flush_events()

    def _execute(
        self, ep: _Endpoint, command: int, p: tuple[float, ...], followups: list[Any]
    ) -> Reply:
        t = self.sim.t_s
        fc = self.sim.fc
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                return Reply(Result.DENIED, f"Arm/disarm: param1 must be 0 or 1, got {p[0]:g}")
            force = math.isfinite(p[1]) and round(p[1]) == fcm.FORCE_DISARM_MAGIC
            return fc.command_arm(t, p[0] == 1.0, force)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not all(math.isfinite(v) for v in p[:2]):
                return Reply(Result.DENIED, "Set mode: base and custom mode must be numbers")
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Reply(Result.DENIED, "Set mode: only PX4 custom modes are supported")
            sub = int(p[2]) if math.isfinite(p[2]) else 0
            return fc.command_set_mode(t, FlightMode(int(p[1]), sub))
        if command == mavlink.MAV_CMD_NAV_LAND:
            return fc.command_set_mode(t, fcm.LAND)
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return fc.command_set_mode(t, fcm.TAKEOFF)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(ep, p[0], p[1])
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            stream = ep.streams.get(msg_id)
            if stream is None:
                return Reply(Result.DENIED, f"Message {p[0]:g} is not streamed")
            interval = min(stream.interval_us, INT32_MAX) if stream.interval_us > 0 else -1
            followups.append(ep.mav.message_interval_encode(msg_id, interval))
            return fcm.ACCEPTED
        if command in (
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        ):
            msg_id = (
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                else (int(p[0]) if math.isfinite(p[0]) else -1)
            )
            if msg_id not in REQUESTABLE:
                return Reply(Result.DENIED, f"Message {p[0]:g} cannot be requested")
            out = self._builders[msg_id](ep)
            if out is None:
                return Reply(Result.TEMPORARILY_REJECTED, f"Message {msg_id} has no data yet")
            followups.append(out)
            return fcm.ACCEPTED
        return Reply(Result.UNSUPPORTED, f"Command {command} not supported")

    def _set_interval(self, ep: _Endpoint, msg_param: float, interval_param: float) -> Reply:
        if not (math.isfinite(msg_param) and math.isfinite(interval_param)):
            return Reply(Result.DENIED, "Message interval: parameters must be numbers")
        msg_id = int(msg_param)
        stream = ep.streams.get(msg_id)
        if stream is None:
            return Reply(Result.DENIED, f"Message {msg_id} is not streamed by this vehicle")
        if interval_param == 0:
            hz = DEFAULT_RATES_HZ[msg_id]
            interval = round(1e6 / hz) if hz > 0 else 0
        elif interval_param < 0:
            interval = 0
        elif interval_param > INT32_MAX:
            return Reply(
                Result.DENIED,
                f"Message interval {interval_param:g} us is longer than MESSAGE_INTERVAL can report",
            )
        else:
            tick_us = max(1, round(1e6 / self.sim.physics_rate_hz))
            interval = max(round(interval_param), tick_us)
        stream.interval_us = interval
        stream.next_due_us = self.sim.t_us
        ep.recompute_next_due()
        return fcm.ACCEPTED

    # ------------------------------------------------------------ parameters

    def _param_value(self, ep: _Endpoint, name: str) -> Any:
        names = sorted(fcm.PARAM_SPECS)
        return ep.mav.param_value_encode(
            name.encode(),
            float(self.sim.fc.params[name]),
            mavlink.MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
        )

    def _on_param_request_list(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        for name in sorted(fcm.PARAM_SPECS):
            ep.reply(addr, self._param_value(ep, name))

    def _on_param_request_read(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        names = sorted(fcm.PARAM_SPECS)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        else:
            name = _param_name(msg.param_id)
        if name not in fcm.PARAM_SPECS:
            self.reporter.log(
                "param", f"PARAM_REQUEST_READ for unknown {msg.param_id!r}/{msg.param_index}"
            )
            return
        ep.reply(addr, self._param_value(ep, name))

    def _on_param_set(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        if not self._addressed_to_us(msg):
            return
        name = _param_name(msg.param_id)
        reply = self.sim.fc.set_param(name, msg.param_value)
        if not reply.accepted:
            self.stats.rejected_params += 1
            if self.reporter.log("param-set", f"PARAM_SET rejected: {reply.reason}"):
                self._statustext(Severity.WARNING, reply.reason)
            if name not in fcm.PARAM_SPECS:
                return
        else:
            self._statustext(Severity.INFO, f"{name} set to {self.sim.fc.params[name]:g}")
        ep.reply(addr, self._param_value(ep, name))

    def _on_timesync(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        """Answer a TIMESYNC request (tc1 == 0) as PX4's MavlinkTimesync does: tc1 = our
        clock in ns, ts1 echoed, addressed to the sender where the dialect has target ids."""
        if msg.tc1 != 0:
            return
        now_ns = self.sim.t_us * 1000
        if TIMESYNC_HAS_TARGET:
            reply = ep.mav.timesync_encode(
                now_ns, msg.ts1, msg.get_srcSystem(), msg.get_srcComponent()
            )
        else:
            reply = ep.mav.timesync_encode(now_ns, msg.ts1)
        ep.reply(addr, reply)

    def _on_ignore(self, ep: _Endpoint, msg: Any, addr: Address) -> None:
        return

    # ------------------------------------------------------------ sending

    def _statustext(self, severity: Severity, text: str) -> None:
        """STATUSTEXT to every endpoint; long texts go out in MAVLink 2 chunks."""
        raw = text.encode("utf-8", errors="replace")
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)] or [b""]
        text_id = 0 if len(chunks) == 1 else (self.stats.messages % 65535) + 1
        for ep in self.endpoints:
            for seq, chunk in enumerate(chunks):
                ep.send(ep.mav.statustext_encode(int(severity), chunk, text_id, seq))

    def _flush_events(self) -> None:
        for event in self.sim.fc.take_events():
            self.reporter.log("event", f"t={event.t_s:.3f} s: {event.text}", limited=False)
            self._statustext(event.severity, event.text)

    def _wall_heartbeats(self, now: float) -> None:
        for ep in self.endpoints:
            due = now - ep.last_heartbeat_wall >= HEARTBEAT_WALL_PERIOD_S
            if due and ep.send(self._heartbeat(ep)):
                ep.last_heartbeat_wall = now

    def _send_due_telemetry(self) -> None:
        if self.sim.fc.events:
            self._flush_events()
        t_us = self.sim.t_us
        builders = self._builders
        for ep in self.endpoints:
            if not ep.remotes or t_us < ep.next_any_due_us:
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

    def _snapshot(self) -> _Snapshot:
        """Telemetry values at the current tick in MAVLink frames (each computed once)."""
        if self._snap.tick != self.sim.tick:
            self._snap = _Snapshot(self.sim.tick, self.sim.measurement(), self.sim.t_us // 1000)
        return self._snap

    def _heartbeat(self, ep: _Endpoint) -> Any:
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

    def _sys_status(self, ep: _Endpoint) -> Any:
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

    def _extended_sys_state(self, ep: _Endpoint) -> Any:
        return ep.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.sim.fc.extended_landed_state)
        )

    def _attitude(self, ep: _Endpoint) -> Any:
        s = self._snapshot()
        r, p, y = s.euler
        wx, wy, wz = s.rates
        if ep.fast_pack and not ep.mav.signing.sign_outgoing:
            payload = _ATTITUDE_STRUCT.pack(s.t_ms, r, p, y, wx, wy, wz)
            return (_ATTITUDE_ENCODER, payload)
        return ep.mav.attitude_encode(s.t_ms, r, p, y, wx, wy, wz)

    def _attitude_quaternion(self, ep: _Endpoint) -> Any:
        s = self._snapshot()
        q = s.q
        wx, wy, wz = s.rates
        return ep.mav.attitude_quaternion_encode(
            self.sim.t_us // 1000, q[0], q[1], q[2], q[3], wx, wy, wz
        )

    def _local_position_ned(self, ep: _Endpoint) -> Any:
        s = self._snapshot()
        x, y, z = s.pos
        vx, vy, vz = s.vel
        if ep.fast_pack and not ep.mav.signing.sign_outgoing:
            payload = _LOCAL_POSITION_STRUCT.pack(s.t_ms, x, y, z, vx, vy, vz)
            return (_LOCAL_POSITION_ENCODER, payload)
        return ep.mav.local_position_ned_encode(s.t_ms, x, y, z, vx, vy, vz)

    def _attitude_target(self, ep: _Endpoint) -> Any:
        target = self.sim.fc.attitude_target
        if target is None:
            return None
        wx, wy, wz = target.rate_frd_rad_s
        return ep.mav.attitude_target_encode(
            self.sim.t_us // 1000,
            target.type_mask,
            list(target.q_ned_frd),
            wx,
            wy,
            wz,
            target.thrust,
        )

    def _home_position(self, ep: _Endpoint) -> Any:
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

    def _highres_imu(self, ep: _Endpoint) -> Any:
        s = self._snapshot()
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

    def _odometry(self, ep: _Endpoint) -> Any:
        s = self._snapshot()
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

    def _fresh_motor_output(self, ep: _Endpoint, msg_id: int, tick: int) -> bool:
        """True once per flight-controller cycle and stream (PX4 sends on a new topic)."""
        if ep.motor_sent_tick.get(msg_id) == tick:
            return False
        ep.motor_sent_tick[msg_id] = tick
        return True

    def _motor_pwm_us(self) -> list[float]:
        """The mixer's outputs as PWM pulse widths (us); 0 while disarmed."""
        if not self.sim.fc.armed:
            return [0.0] * 4
        return self.sim.fc.allocator.pwm_for_commands_us(self.sim.motor_command)

    def _actuator_output_status(self, ep: _Endpoint) -> Any:
        # PX4: time_usec = actuator_outputs.timestamp (when the mixer wrote them), the
        # outputs as the output driver's values (PWM us here), active = outputs in use
        t_us = self.sim.motor_command_t_us
        if not self._fresh_motor_output(ep, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, t_us):
            return None
        return ep.mav.actuator_output_status_encode(t_us, 4, self._motor_pwm_us() + [0.0] * 28)

    def _servo_output_raw(self, ep: _Endpoint) -> Any:
        # ArduPilot style: uint32 time_usec, uint16 pulse widths, port 0 = servos 1-8
        t_us = self.sim.motor_command_t_us
        if not self._fresh_motor_output(ep, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, t_us):
            return None
        pwm = [round(v) for v in self._motor_pwm_us()]
        return ep.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0, *([0] * 8))

    def _esc_status(self, ep: _Endpoint) -> Any:
        # PX4 with ESC telemetry: the rotors' speeds now (int32 rpm), ESCs 1-4 (index 0).
        # Framed by companion.wire (pymavlink here lacks the message), so unsigned links only.
        t_us = self.sim.t_us
        if not ep.fast_pack or ep.mav.signing.sign_outgoing:
            return None
        if not self._fresh_motor_output(ep, ESC_STATUS_ID, t_us):
            return None
        rpm = [round(w / RAD_S_PER_RPM) for w in self.sim.plant.omega_rad_s]
        payload = pack_esc_status(0, t_us, rpm, [ESC_VOLTAGE_V] * 4, [0.0] * 4)
        return (_ESC_STATUS_ENCODER, payload)

    def _autopilot_version(self, ep: _Endpoint) -> Any:
        return ep.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1
        )


class _Snapshot:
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
        self.euler = _euler_zyx(q)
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


def _euler_zyx(q: list[float]) -> list[float]:
    """ZYX (roll, pitch, yaw) of a unit quaternion (w, x, y, z), in the quaternion's own frames.

    The same formulas as :func:`companion.frames.euler_from_quat`, in plain floats because
    every ATTITUDE message needs them.
    """
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return [roll, pitch, yaw]


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00")

"""The MAVLink shell: a pymavlink connection speaking for the companion.

It identifies itself as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, component
MAV_COMP_ID_ONBOARD_COMPUTER) with a 1 Hz heartbeat, finds the vehicle by its heartbeat,
sends COMMAND_LONG with acknowledgement, retries and typed errors, decodes ATTITUDE and
LOCAL_POSITION_NED into the paper's frames (through :mod:`companion.frames`, the only
converter) and sends the two setpoint messages of the contract (DESIGN section 5).

Every packet in either direction can go to a :class:`companion.flightlog.FlightLog`.
Malformed or unknown input is counted and dropped; it never raises out of :meth:`Link.recv`.
The wall clock is injected (``clock``) so timeouts are testable; the maths it calls is pure.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion import frames
from companion.flightlog import FlightLog
from companion.scheduler import DeadlineScheduler
from companion.state import VehicleState

mavlink = mavutil.mavlink

DEFAULT_URL = "udpin:0.0.0.0:14540"
DEFAULT_BAUD = 57600
COMPANION_SYSTEM_ID = 1
COMPANION_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 3
MS_PER_S = 1000.0
US_PER_S = 1_000_000
MAX_MESSAGES_PER_RECV = 64
"""Bound on how many buffered messages one :meth:`Link.drain` call handles."""

PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_LAND = 6
HIL_CONTROLS_COUNT = 16
MOTOR_COUNT = 4
MAX_SKEW_S = 0.05
"""ATTITUDE and LOCAL_POSITION_NED further apart than this do not make one state."""

_NOT_VEHICLE_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
    }
)

_PARSE_ERRORS = (
    mavlink.MAVError,
    struct.error,
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    UnicodeDecodeError,
    AttributeError,
)
"""What pymavlink raises on garbage; caught so bad input never stops the companion."""


class LinkError(RuntimeError):
    """Base of every error of the MAVLink link."""


class ConnectError(LinkError):
    """The connection URL cannot be opened."""


class VehicleNotFoundError(LinkError):
    """No vehicle heartbeat arrived in time."""


class CommandError(LinkError):
    """A command was not accepted; ``command`` and ``result`` say which and how."""

    def __init__(self, command: int, result: int | None, message: str) -> None:
        self.command = command
        self.result = result
        super().__init__(message)


class CommandDeniedError(CommandError):
    """The vehicle answered MAV_RESULT_DENIED."""


class CommandUnsupportedError(CommandError):
    """The vehicle answered MAV_RESULT_UNSUPPORTED."""


class CommandFailedError(CommandError):
    """The vehicle answered FAILED, TEMPORARILY_REJECTED or CANCELLED."""


class CommandTimeoutError(CommandError):
    """No acknowledgement after every retry."""


def command_name(command: int) -> str:
    """MAV_CMD name of a command id (its number when unknown)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


def result_name(result: int) -> str:
    """MAV_RESULT name of an acknowledgement result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def error_for_result(command: int, result: int) -> CommandError:
    """The typed error for a refusing COMMAND_ACK result."""
    text = f"{command_name(command)} refused: {result_name(result)}"
    if result == mavlink.MAV_RESULT_DENIED:
        return CommandDeniedError(command, result, text)
    if result == mavlink.MAV_RESULT_UNSUPPORTED:
        return CommandUnsupportedError(command, result, text)
    return CommandFailedError(command, result, text)


@dataclass
class PendingCommand:
    """A COMMAND_LONG in flight: resent on timeout, settled by its COMMAND_ACK."""

    command: int
    params: tuple[float, ...]
    timeout_s: float
    retries: int
    deadline_s: float
    sends: int = 1
    done: bool = False
    result: int | None = None
    error: CommandError | None = None

    @property
    def pending(self) -> bool:
        """True until accepted, refused or timed out."""
        return not self.done

    @property
    def accepted(self) -> bool:
        """True once the vehicle answered MAV_RESULT_ACCEPTED."""
        return self.done and self.error is None


@dataclass
class VehicleInfo:
    """What the vehicle's heartbeats say."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    last_heartbeat_s: float = -math.inf
    heartbeats: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED

    @property
    def armed(self) -> bool:
        """SAFETY_ARMED is set in base_mode."""
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def px4_main_mode(self) -> int:
        """PX4 main mode from custom_mode (main_mode << 16 | sub_mode << 24)."""
        return (self.custom_mode >> 16) & 0xFF

    @property
    def px4_sub_mode(self) -> int:
        """PX4 sub mode from custom_mode."""
        return (self.custom_mode >> 24) & 0xFF

    @property
    def offboard(self) -> bool:
        """The vehicle reports PX4 OFFBOARD."""
        return (
            bool(self.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            and self.px4_main_mode == PX4_MAIN_MODE_OFFBOARD
        )


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """True for a heartbeat of an autopilot, not of a ground station or companion."""
    return mav_type not in _NOT_VEHICLE_TYPES and autopilot != mavlink.MAV_AUTOPILOT_INVALID


def state_from_mavlink(
    time_boot_ms: int,
    euler_ned_frd_rad: Sequence[float],
    rate_frd_rad_s: Sequence[float],
    pos_ned_m: Sequence[float],
    vel_ned_m_s: Sequence[float],
) -> VehicleState:
    """ATTITUDE and LOCAL_POSITION_NED fields to a :class:`VehicleState` in NWU/FLU."""
    return VehicleState(
        t_s=time_boot_ms / MS_PER_S,
        pos_nwu_m=frames.ned_to_nwu(pos_ned_m),
        vel_nwu_m_s=frames.ned_to_nwu(vel_ned_m_s),
        euler_rad=frames.euler_ned_frd_to_nwu_flu(euler_ned_frd_rad),
        rate_flu_rad_s=frames.frd_to_flu(rate_frd_rad_s),
    )


class TelemetryAssembler:
    """Pairs ATTITUDE with LOCAL_POSITION_NED into fresh states (pure: fields in, state out).

    A state is fresh when both messages arrived since the previous state, both stamped later
    than it and within :data:`MAX_SKEW_S` of each other; its time is the attitude's.
    Non-finite fields are rejected (counted in ``rejected``).
    """

    def __init__(self) -> None:
        self._attitude: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None
        self._position: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None
        self._last_ms = -1
        self.rejected = 0
        self.states = 0

    @property
    def last_time_s(self) -> float | None:
        """Time of the last fresh state, or None."""
        return None if self._last_ms < 0 else self._last_ms / MS_PER_S

    def attitude(
        self,
        time_boot_ms: int,
        euler_ned_frd_rad: Sequence[float],
        rate_frd_rad_s: Sequence[float],
    ) -> VehicleState | None:
        """Feed ATTITUDE; returns a fresh state when this completes one."""
        if not self._usable(time_boot_ms, (*euler_ned_frd_rad, *rate_frd_rad_s)):
            return None
        self._attitude = (int(time_boot_ms), tuple(euler_ned_frd_rad), tuple(rate_frd_rad_s))
        return self._emit()

    def local_position(
        self, time_boot_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]
    ) -> VehicleState | None:
        """Feed LOCAL_POSITION_NED; returns a fresh state when this completes one."""
        if not self._usable(time_boot_ms, (*pos_ned_m, *vel_ned_m_s)):
            return None
        self._position = (int(time_boot_ms), tuple(pos_ned_m), tuple(vel_ned_m_s))
        return self._emit()

    def _usable(self, time_boot_ms: int, values: Sequence[float]) -> bool:
        if not all(math.isfinite(v) for v in values) or time_boot_ms <= self._last_ms:
            self.rejected += 1
            return False
        return True

    def _emit(self) -> VehicleState | None:
        if self._attitude is None or self._position is None:
            return None
        t_att, euler, rate = self._attitude
        t_pos, pos, vel = self._position
        if abs(t_att - t_pos) > MAX_SKEW_S * MS_PER_S:
            # Keep the newer half: the older one can never pair with anything fresh.
            if t_att < t_pos:
                self._attitude = None
            else:
                self._position = None
            return None
        self._attitude = None
        self._position = None
        self._last_ms = t_att
        self.states += 1
        return state_from_mavlink(t_att, euler, rate, pos, vel)


@dataclass
class LinkStats:
    """Counters of the link, reported at the end of a flight."""

    received: int = 0
    sent: int = 0
    bad_packets: int = 0
    foreign: int = 0
    command_resends: int = 0
    statustexts: list[str] = field(default_factory=list)


class Link:
    """A pymavlink connection with the companion's identity, commands and setpoints."""

    def __init__(
        self,
        url: str = DEFAULT_URL,
        *,
        baud: int = DEFAULT_BAUD,
        source_system: int = COMPANION_SYSTEM_ID,
        source_component: int = COMPANION_COMPONENT_ID,
        log: FlightLog | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
    ) -> None:
        """Open ``url`` (any pymavlink connection string: udpin:, udpout:, tcp:, a serial
        device); :class:`ConnectError` when it cannot be opened."""
        try:
            self._conn = mavutil.mavlink_connection(
                url,
                baud=baud,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=True,
            )
        except (OSError, ValueError) as exc:
            raise ConnectError(f"cannot open {url!r}: {exc}") from exc
        except Exception as exc:  # pyserial's SerialException and friends
            if type(exc).__module__.startswith("serial"):
                raise ConnectError(f"cannot open {url!r}: {exc}") from exc
            raise
        self.url = url
        self._mav = self._conn.mav
        self._mav.robust_parsing = True
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self.log = log
        self.clock = clock
        self.wall = wall
        self.stats = LinkStats()
        self.telemetry = TelemetryAssembler()
        self.vehicle: VehicleInfo | None = None
        self._heartbeat = DeadlineScheduler(heartbeat_period_s)
        self._pending: dict[int, PendingCommand] = {}
        self.last_rx_s = -math.inf
        self._fresh: list[VehicleState] = []
        self._mav.set_send_callback(self._on_send)

    # ----- plumbing -------------------------------------------------------------------

    @property
    def local_port(self) -> int | None:
        """The local UDP port (useful with ``udpin:127.0.0.1:0``), None when not UDP."""
        sock = getattr(self._conn, "port", None)
        try:
            return int(sock.getsockname()[1]) if sock is not None else None
        except (OSError, AttributeError, TypeError):
            return None

    def close(self) -> None:
        """Close the connection."""
        self._conn.close()

    def _on_send(self, msg: Any) -> None:
        self.stats.sent += 1
        if self.log is not None:
            self.log.packet(msg.get_msgbuf(), self.wall(), self.clock())

    def _send(self, msg: Any) -> None:
        # A link that is down (a serial device unplugged) shows as silence, which the
        # runtime's stale-telemetry and lost-link failsafes handle.
        with contextlib.suppress(OSError):
            self._mav.send(msg)

    def recv(self, timeout_s: float = 0.0) -> Any | None:
        """Receive and handle one message, waiting up to ``timeout_s``; None when nothing
        (or nothing valid) arrived. Never raises on bad input."""
        msg = self._recv_one()
        if msg is None and timeout_s > 0:
            try:
                self._conn.select(timeout_s)
            except (OSError, ValueError):
                return None
            msg = self._recv_one()
        return msg

    def drain(self, timeout_s: float = 0.0) -> list[Any]:
        """Every message already waiting (after waiting up to ``timeout_s`` for the first)."""
        first = self.recv(timeout_s)
        if first is None:
            return []
        out = [first]
        while len(out) < MAX_MESSAGES_PER_RECV:
            msg = self._recv_one()
            if msg is None:
                break
            out.append(msg)
        return out

    def _next_message(self) -> Any | None:
        if not self._datagrams:
            return self._conn.recv_msg()
        msg = self._mav.parse_char(b"")
        if msg is not None:
            return msg
        if self._mav.buf_len() > 0:
            # Over UDP a frame never continues in the next datagram: a cut one is garbage,
            # and keeping it would swallow the valid frames that follow.
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            self.stats.bad_packets += 1
        data = self._conn.recv()
        if not data:
            return None
        return self._mav.parse_char(data)

    def _recv_one(self) -> Any | None:
        try:
            msg = self._next_message()
        except _PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        except OSError:
            return None
        if msg is None:
            return None
        mtype = msg.get_type()
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            self.stats.bad_packets += 1
            return None
        self.stats.received += 1
        now = self.clock()
        if self.log is not None:
            self.log.packet(msg.get_msgbuf(), self.wall(), now)
        try:
            self._handle(msg, mtype, now)
        except _PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        return msg

    def _from_vehicle(self, msg: Any) -> bool:
        if self.vehicle is None:
            return False
        return msg.get_srcSystem() == self.vehicle.system_id

    def _handle(self, msg: Any, mtype: str, now: float) -> None:
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, now)
            return
        if not self._from_vehicle(msg):
            self.stats.foreign += 1
            return
        self.last_rx_s = now
        if mtype == "ATTITUDE":
            state = self.telemetry.attitude(
                msg.time_boot_ms,
                (msg.roll, msg.pitch, msg.yaw),
                (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
            )
            if state is not None:
                self._fresh.append(state)
        elif mtype == "LOCAL_POSITION_NED":
            state = self.telemetry.local_position(
                msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            )
            if state is not None:
                self._fresh.append(state)
        elif mtype == "COMMAND_ACK":
            self._on_ack(msg, now)
        elif mtype == "EXTENDED_SYS_STATE":
            self.vehicle.landed_state = int(msg.landed_state)
        elif mtype == "STATUSTEXT":
            self.stats.statustexts.append(str(msg.text))

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.vehicle is None:
            if not is_vehicle_heartbeat(msg.type, msg.autopilot):
                self.stats.foreign += 1
                return
            self.vehicle = VehicleInfo(src[0], src[1], int(msg.type), int(msg.autopilot))
        elif src != (self.vehicle.system_id, self.vehicle.component_id):
            self.stats.foreign += 1
            return
        self.vehicle.base_mode = int(msg.base_mode)
        self.vehicle.custom_mode = int(msg.custom_mode)
        self.vehicle.system_status = int(msg.system_status)
        self.vehicle.last_heartbeat_s = now
        self.vehicle.heartbeats += 1
        self.last_rx_s = now

    def take_states(self) -> list[VehicleState]:
        """Fresh states assembled since the last call, oldest first."""
        out, self._fresh = self._fresh, []
        return out

    # ----- heartbeat, commands ----------------------------------------------------------

    def send_heartbeat(self) -> None:
        """Our own heartbeat: an onboard controller, active."""
        self._send(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def service(self, now_s: float | None = None) -> None:
        """Send the heartbeat when due and resend or time out pending commands."""
        now = self.clock() if now_s is None else now_s
        if self._heartbeat.poll(now) is not None:
            self.send_heartbeat()
        for pending in list(self._pending.values()):
            if now < pending.deadline_s:
                continue
            if pending.sends <= pending.retries:
                pending.sends += 1
                pending.deadline_s = now + pending.timeout_s
                self.stats.command_resends += 1
                self._send_command(pending.command, pending.params, pending.sends - 1)
            else:
                self._settle(
                    pending,
                    None,
                    CommandTimeoutError(
                        pending.command,
                        None,
                        f"{command_name(pending.command)}: no acknowledgement after "
                        f"{pending.sends} sends of {pending.timeout_s:g} s",
                    ),
                )

    def wait_vehicle(
        self, timeout_s: float, on_message: Callable[[Any], None] | None = None
    ) -> VehicleInfo:
        """Heartbeat until a vehicle's heartbeat arrives; :class:`VehicleNotFoundError` after
        ``timeout_s`` of the injected clock."""
        end = self.clock() + timeout_s
        while self.vehicle is None:
            now = self.clock()
            if now >= end:
                raise VehicleNotFoundError(f"no vehicle heartbeat on {self.url} in {timeout_s:g} s")
            self.service(now)
            msg = self.recv(min(0.05, max(0.0, end - now)))
            if msg is not None and on_message is not None:
                on_message(msg)
        return self.vehicle

    def _target(self) -> tuple[int, int]:
        if self.vehicle is None:
            raise LinkError("no vehicle yet: wait for its heartbeat first")
        return self.vehicle.system_id, self.vehicle.component_id

    def _send_command(self, command: int, params: tuple[float, ...], confirmation: int) -> None:
        system, component = self._target()
        self._send(self._mav.command_long_encode(system, component, command, confirmation, *params))

    def start_command(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> PendingCommand:
        """Send a COMMAND_LONG and return its :class:`PendingCommand`; :meth:`recv` settles
        it, :meth:`service` resends it. Unused params go as NaN, as the spec wants."""
        if len(params) > 7:
            raise ValueError("COMMAND_LONG has 7 params")
        full = tuple(float(p) for p in params) + (math.nan,) * (7 - len(params))
        previous = self._pending.get(command)
        if previous is not None:
            self._settle(
                previous,
                None,
                CommandFailedError(command, None, f"{command_name(command)}: superseded"),
            )
        pending = PendingCommand(
            command=command,
            params=full,
            timeout_s=timeout_s,
            retries=retries,
            deadline_s=self.clock() + timeout_s,
        )
        self._pending[command] = pending
        self._send_command(command, full, 0)
        return pending

    def _settle(self, pending: PendingCommand, result: int | None, error: CommandError | None):
        pending.done = True
        pending.result = result
        pending.error = error
        if self._pending.get(pending.command) is pending:
            del self._pending[pending.command]

    def _on_ack(self, msg: Any, now: float) -> None:
        pending = self._pending.get(int(msg.command))
        if pending is None:
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, self._mav.srcSystem):
            return
        result = int(msg.result)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._settle(pending, result, None)
        elif result == mavlink.MAV_RESULT_IN_PROGRESS:
            pending.deadline_s = now + pending.timeout_s
        else:
            self._settle(pending, result, error_for_result(pending.command, result))

    def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
        on_message: Callable[[Any], None] | None = None,
    ) -> int:
        """Send a command and wait for its acceptance (the result code); raises
        :class:`CommandDeniedError`, :class:`CommandUnsupportedError`, :class:`CommandFailedError` or
        :class:`CommandTimeoutError`. ``on_message`` sees every message meanwhile, so a caller
        can keep streaming setpoints (a lock-step vehicle advances only on them)."""
        pending = self.start_command(command, params, timeout_s=timeout_s, retries=retries)
        while pending.pending:
            msg = self.recv(min(0.01, timeout_s))
            if msg is not None and on_message is not None:
                on_message(msg)
            self.service()
        if pending.error is not None:
            raise pending.error
        return int(pending.result or 0)

    def set_message_interval(
        self, message_id: int, rate_hz: float, **kwargs: Any
    ) -> PendingCommand:
        """Ask for ``message_id`` at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL)."""
        interval_us = US_PER_S / rate_hz if rate_hz > 0 else -1.0
        return self.start_command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us, 0.0), **kwargs
        )

    # ----- setpoints, text ----------------------------------------------------------------

    def send_attitude_target(
        self,
        time_s: float,
        attitude_nwu_flu: np.ndarray,
        rate_flu_rad_s: np.ndarray,
        thrust_norm: float,
    ) -> None:
        """SET_ATTITUDE_TARGET from the paper's frames: q of FRD in NED, FRD body rates,
        collective thrust as the 0..1 fraction of the maximum."""
        system, component = self._target()
        q = frames.quat_nwu_flu_to_ned_frd(attitude_nwu_flu)
        rates = frames.flu_to_frd(rate_flu_rad_s)
        self._send(
            self._mav.set_attitude_target_encode(
                int(time_s * MS_PER_S) & 0xFFFFFFFF,
                system,
                component,
                0,
                [float(v) for v in q],
                float(rates[0]),
                float(rates[1]),
                float(rates[2]),
                float(np.clip(thrust_norm, 0.0, 1.0)),
            )
        )

    def send_actuator_controls(
        self, time_s: float, motor_commands: np.ndarray, armed: bool, lockstep: bool
    ) -> None:
        """HIL_ACTUATOR_CONTROLS: controls[0..3] the 0..1 motor commands in PX4 order."""
        controls = [0.0] * HIL_CONTROLS_COUNT
        cmds = np.clip(np.asarray(motor_commands, dtype=float), 0.0, 1.0)
        controls[:MOTOR_COUNT] = [float(c) for c in cmds[:MOTOR_COUNT]]
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        flags = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
        self._send(
            self._mav.hil_actuator_controls_encode(int(time_s * US_PER_S), controls, mode, flags)
        )

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """A STATUSTEXT for the vehicle and ground stations (50 characters at most)."""
        self._send(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

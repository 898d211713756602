"""The transport: a pymavlink connection speaking for the companion."""

from __future__ import annotations

import contextlib
import math
import select
import struct
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink import mavutil

from companion import frames
from companion.connect_url import ConnectUrlError, check_connect_url
from companion.flightlog import FlightLog
from companion.link.errors import (
    ConnectError,
    LinkError,
    ParamMismatchError,
    VehicleNotFoundError,
)
from companion.link.motor_reports import (
    _ESC_STATUS_UNKNOWN,
    MOTOR_COUNT,
    MOTOR_REPORT_TYPES,
    US_PER_S,
    MotorReport,
    actuator_output_report,
    esc_status_from_frame,
    motor_report_from_message,
)
from companion.link.requests import Requests
from companion.link.resend import PendingCommand, PendingParam
from companion.link.telemetry import MS_PER_S, TelemetryAssembler
from companion.link.vehicle_info import VehicleInfo, is_vehicle_heartbeat
from companion.scheduler import DeadlineScheduler
from companion.signing import LinkSigning
from companion.state import VehicleState
from companion.wire import (
    INCOMPAT_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    V2_CHECKSUM_LEN,
    V2_HEADER_LEN,
    FastFrame,
    FrameEncoder,
    frame_size,
    next_magic,
    x25_crc,
)

mavlink = mavutil.mavlink

DEFAULT_URL = "udpin:0.0.0.0:14540"
DEFAULT_BAUD = 57600
COMPANION_SYSTEM_ID = 1
COMPANION_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
COMPANION_SIGNING_LINK_ID = 1
"""The companion's MAVLink signing link id (the SITL's streams have their own)."""
HEARTBEAT_SLACK_S = 1e-3
"""Polled this early before a heartbeat deadline (the scheduler has its own tolerance)."""
COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 3


MAX_MESSAGES_PER_RECV = 64
"""Bound on how many buffered messages one :meth:`Link.drain` call handles."""
MAX_DATAGRAMS_PER_PUMP = 64
"""Bound on how many waiting datagrams of the vehicle's one :meth:`Link.pump` call handles."""
MAX_FOREIGN_PER_PUMP = 4096
"""Bound on how many datagrams from other addresses one :meth:`Link.pump` call drops unread
(a few microseconds each): a flood is shed at the rate it comes, not 64 a pump, so the
socket's buffer never fills and drops the vehicle's."""
UDP_MAX_DATAGRAM = 65535
MS_PER_S_INT = 1000


PARAM_FLOAT_TOLERANCE = 1e-6
"""Relative difference a PARAM_VALUE (float32) may have from the value set."""


HIL_CONTROLS_COUNT = 16
_IDLE_12 = (0.0,) * (HIL_CONTROLS_COUNT - MOTOR_COUNT)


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


@dataclass
class LinkStats:
    """Counters of the link, reported at the end of a flight."""

    received: int = 0
    sent: int = 0
    bad_packets: int = 0
    foreign: int = 0
    """Messages from another system or component than the vehicle's."""
    foreign_address: int = 0
    """Datagrams from another UDP address than the vehicle's (dropped unread)."""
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
        signing: LinkSigning | None = None,
    ) -> None:
        """Open ``url`` (any pymavlink connection string: udpin:, udpout:, tcp:, a serial
        device); :class:`ConnectError` when it cannot be opened."""
        try:
            check_connect_url(url)
        except ConnectUrlError as exc:
            raise ConnectError(f"cannot open {exc}") from exc
        try:
            self._conn = mavutil.mavlink_connection(
                url,
                baud=baud,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=True,
            )
        except (OSError, ValueError, OverflowError) as exc:  # OverflowError: port > 65535
            raise ConnectError(f"cannot open {url!r}: {exc}") from exc
        except Exception as exc:  # pyserial's SerialException and friends
            if type(exc).__module__.startswith("serial"):
                raise ConnectError(f"cannot open {url!r}: {exc}") from exc
            raise
        self.url = url
        self._mav = self._conn.mav
        self._mav.robust_parsing = True
        self.signing = signing
        """MAVLink 2 signing (every frame out signed, every frame in checked), or None."""
        if signing is not None:
            signing.attach(self._mav, link_id=COMPANION_SIGNING_LINK_ID, unix_time_s=wall())
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self.log = log
        self.clock = clock
        self.wall = wall
        self.stats = LinkStats()
        self.telemetry = TelemetryAssembler()
        self.vehicle: VehicleInfo | None = None
        self._heartbeat = DeadlineScheduler(heartbeat_period_s)
        self._heartbeat_due_s = -math.inf
        self.requests = Requests(self._mav, self._send, self._target, clock, self.stats)
        """The commands and parameter reads and writes in flight."""
        self.params = self.requests.params
        """Every parameter value the vehicle sent (PARAM_VALUE), by name."""
        self.last_rx_s = -math.inf
        self._datagram_address: tuple[str, int] | None = None
        """The sender of the datagram being handled (None on a stream link)."""
        self._fresh: list[VehicleState] = []
        self._motor_reports: list[MotorReport] = []
        self._mav.set_send_callback(self._on_send)
        # The fast path: datagrams straight from the socket, the loop's messages framed here.
        self._sock = self._conn.port if self._datagrams else None
        self._poller: Any = None
        if self._sock is not None:
            self._poller = select.poll()
            self._poller.register(self._sock.fileno(), select.POLLIN)
        self._inbox: deque[Any] = deque()
        self.last_datagram_s = 0.0
        """How long handling the last datagram took (decode, states, log), s."""
        # msg id -> (unpacker, full payload size, crc_extra byte, handler, type name); the
        # handler takes the wire-order fields and returns a fresh state or None.
        self._fast_rx = {
            cls.id: (cls.unpacker, cls.unpacker.size, bytes([cls.crc_extra]), feed, cls.msgname)
            for cls, feed in (
                (mavlink.MAVLink_attitude_message, self.telemetry.attitude_fields),
                (
                    mavlink.MAVLink_local_position_ned_message,
                    self.telemetry.local_position_fields,
                ),
                # the setpoint echoes, at the echo rate
                (mavlink.MAVLink_actuator_output_status_message, self._on_actuator_outputs),
                (mavlink.MAVLink_attitude_target_message, self._on_attitude_target),
            )
        }
        if signing is not None:
            # The fast path takes only unsigned frames: on a signed link every frame goes
            # through pymavlink, whose decode asks the signing check.
            self._fast_rx = {}
        v2 = float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0
        self._fast_tx = v2 and self._sock is not None
        self._actuator_encoder = FrameEncoder(
            mavlink.MAVLink_hil_actuator_controls_message, source_system, source_component
        )
        self._attitude_encoder = FrameEncoder(
            mavlink.MAVLink_set_attitude_target_message, source_system, source_component
        )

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

    def _send_frame(self, frame: bytes) -> None:
        """Send a frame built by a :class:`FrameEncoder` (it used ``self._mav.seq``)."""
        mav = self._mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
        conn = self._conn
        try:
            if conn.udp_server and conn.timeout <= 0:
                for address in conn.clients:
                    self._sock.sendto(frame, address)
            else:
                conn.write(frame)
        except OSError:
            pass
        self.stats.sent += 1
        if self.log is not None:
            self.log.packet(frame, self.wall(), self.clock())

    def _fast_sending(self) -> bool:
        # Signed links keep pymavlink's packing (it signs); the fast frames are unsigned.
        return self._fast_tx and not self._mav.signing.sign_outgoing

    def recv(self, timeout_s: float = 0.0) -> Any | None:
        """Receive and handle one message, waiting up to ``timeout_s``; None when nothing
        (or nothing valid) arrived. Never raises on bad input. Telemetry decoded on the fast
        path comes back as a :class:`FastFrame`, the rest as pymavlink messages."""
        msg = self._recv_one()
        if msg is None and timeout_s > 0:
            if not self._wait_readable(timeout_s):
                return None
            msg = self._recv_one()
        return msg

    def _wait_readable(self, timeout_s: float) -> bool:
        try:
            if self._poller is not None:
                return bool(self._poller.poll(timeout_s * MS_PER_S))
            self._conn.select(timeout_s)
        except (OSError, ValueError):
            return False
        return True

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

    def pump(self, timeout_s: float = 0.0) -> int:
        """Handle every waiting datagram (after waiting up to ``timeout_s`` for the first)
        without returning the messages; how many messages were handled. The control loop's
        receive: states come out of :meth:`take_states`."""
        if self._sock is None:
            return len(self.drain(timeout_s))
        handled = len(self._inbox)
        self._inbox.clear()
        poll = self._poller.poll
        try:
            ready = poll(timeout_s * MS_PER_S if timeout_s > 0 else 0)
        except (OSError, ValueError):
            return handled
        datagrams = 0
        shed = 0
        while ready and datagrams < MAX_DATAGRAMS_PER_PUMP and shed < MAX_FOREIGN_PER_PUMP:
            data = self._read_datagram()
            if data is None:
                break
            if data:
                datagrams += 1
                handled += self._process_datagram(data, None)
                ready = poll(0)
            else:  # another address's, dropped unread: read on (EAGAIN ends the loop)
                shed += 1
        return handled

    def _read_datagram(self) -> bytes | None:
        """The next datagram (empty when it came from an address other than the vehicle's,
        counted in ``stats.foreign_address``); None when nothing is waiting."""
        conn = self._conn
        try:
            data, address = self._sock.recvfrom(UDP_MAX_DATAGRAM)
        except OSError:  # nothing waiting (EAGAIN), or ICMP refused from a dead peer
            return None
        vehicle = self.vehicle
        if vehicle is not None and vehicle.address is not None and address != vehicle.address:
            self.stats.foreign_address += 1
            return b""
        self._datagram_address = address
        if conn.udp_server:
            if address not in conn.clients:
                conn.clients.add(address)
            if conn.timeout > 0:
                conn.clients_last_alive[address] = time.time()
        elif conn.broadcast:
            conn.last_address = address
        return data

    def _process_datagram(self, data: bytes, inbox: deque[Any] | None) -> int:
        """Handle every frame of one datagram (a frame never continues in the next one over
        UDP); frames go to ``inbox`` when given. How many valid messages it held."""
        now = self.clock()
        stats = self.stats
        size_total = len(data)
        pos = 0
        handled = 0
        records: list[bytes] | None = [] if self.log is not None else None
        fast_rx = self._fast_rx
        crc = x25_crc
        while pos < size_total:
            magic = data[pos]
            if magic == MAGIC_V2 and pos + V2_HEADER_LEN <= size_total:
                # The loop's telemetry, inline: this runs twice per control period.
                payload_end = pos + V2_HEADER_LEN + data[pos + 1]
                fast = fast_rx.get(data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16)
                if (
                    fast is not None
                    and payload_end + V2_CHECKSUM_LEN <= size_total
                    and not data[pos + 2] & INCOMPAT_SIGNED
                ):
                    unpacker, full, crc_extra, feed, mtype = fast
                    frame_end = payload_end + V2_CHECKSUM_LEN
                    # The CRC over header, payload, crc_extra and the sent CRC is 0 when intact.
                    checked = data[pos + 1 : payload_end] + crc_extra + data[payload_end:frame_end]
                    if crc(checked) != 0:
                        stats.bad_packets += 1
                        pos += 1
                        continue
                    if payload_end - pos - V2_HEADER_LEN >= full:
                        fields = unpacker.unpack_from(data, pos + V2_HEADER_LEN)
                    else:  # MAVLink 2 trims trailing zeros
                        payload = data[pos + V2_HEADER_LEN : payload_end]
                        fields = unpacker.unpack(payload + bytes(full - len(payload)))
                    sysid = data[pos + 5]
                    vehicle = self.vehicle
                    if (
                        vehicle is None
                        or sysid != vehicle.system_id
                        or data[pos + 6] != vehicle.component_id
                    ):
                        stats.foreign += 1
                    else:
                        self.last_rx_s = now
                        state = feed(fields)
                        if state is not None:
                            self._fresh.append(state)
                    handled += 1
                    if records is not None:
                        records.append(data[pos:frame_end])
                    if inbox is not None:
                        inbox.append(FastFrame(mtype, sysid, data[pos + 6]))
                    pos = frame_end
                    continue
            if magic != MAGIC_V2 and magic != MAGIC_V1:
                stats.bad_packets += 1
                pos = next_magic(data, pos + 1)
                if pos < 0:
                    break
                continue
            size = frame_size(data, pos)
            if size == 0 or pos + size > size_total:
                stats.bad_packets += 1  # a cut frame: the rest of the datagram is lost
                break
            msg = self._frame(data, pos, size, now)
            if msg is None:
                stats.bad_packets += 1
                pos += 1  # resynchronise on the next start byte
                continue
            handled += 1
            if records is not None:
                records.append(data[pos : pos + size])
            if inbox is not None:
                inbox.append(msg)
            pos += size
        stats.received += handled
        if records:
            self.log.packets(records, self.wall(), now)
        self.last_datagram_s = self.clock() - now
        return handled

    def _frame(self, data: bytes, pos: int, size: int, now: float) -> Any | None:
        """Decode and handle one complete frame with pymavlink; None when it is not valid."""
        try:
            msg = self._mav.decode(bytearray(data[pos : pos + size]))
        except _PARSE_ERRORS:
            return None
        if msg is None:
            return None
        mtype = self._message_type(msg)
        if mtype is None:
            return None
        try:
            self._handle(msg, mtype, now)
        except _PARSE_ERRORS:
            return None
        return msg

    def _message_type(self, msg: Any) -> str | None:
        """The type of a decoded message to handle; None for one that is not: garbage, an
        unknown message, or an ESC_STATUS (which the dialect may not know: handled here)."""
        mtype = msg.get_type()
        if mtype == _ESC_STATUS_UNKNOWN:
            self._on_esc_status_frame(msg.data)
            return None
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            return None
        return mtype

    def _next_message(self) -> Any | None:
        return self._conn.recv_msg()

    def _recv_one(self) -> Any | None:
        if self._sock is not None:
            inbox = self._inbox
            while not inbox:
                data = self._read_datagram()
                if data is None:
                    return None
                self._process_datagram(data, inbox)
            return inbox.popleft()
        try:
            msg = self._next_message()
        except _PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        except OSError:
            return None
        if msg is None:
            return None
        mtype = self._message_type(msg)
        if mtype is None:
            if msg.get_type() != _ESC_STATUS_UNKNOWN:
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
        vehicle = self.vehicle
        if vehicle is None:
            return False
        return (msg.get_srcSystem(), msg.get_srcComponent()) == (
            vehicle.system_id,
            vehicle.component_id,
        )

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
        elif mtype in MOTOR_REPORT_TYPES:
            report = motor_report_from_message(msg, mtype)
            if report is not None:
                self._on_motor_report(report)
        elif mtype == "COMMAND_ACK":
            self.requests.on_ack(msg, now)
        elif mtype == "EXTENDED_SYS_STATE":
            self.vehicle.landed_state = int(msg.landed_state)
            self.vehicle.sys_states += 1
        elif mtype == "ATTITUDE_TARGET":
            self._on_attitude_target((msg.time_boot_ms, *msg.q, 0.0, 0.0, 0.0, msg.thrust))
        elif mtype == "PARAM_VALUE":
            self.requests.on_param_value(msg)
        elif mtype == "STATUSTEXT":
            self.stats.statustexts.append(str(msg.text))

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.vehicle is None:
            if not is_vehicle_heartbeat(msg.type, msg.autopilot):
                self.stats.foreign += 1
                return
            self.vehicle = VehicleInfo(src[0], src[1], int(msg.type), int(msg.autopilot))
            self._bind(self._datagram_address)
        elif src != (self.vehicle.system_id, self.vehicle.component_id):
            self.stats.foreign += 1
            return
        self.vehicle.base_mode = int(msg.base_mode)
        self.vehicle.custom_mode = int(msg.custom_mode)
        self.vehicle.system_status = int(msg.system_status)
        self.vehicle.last_heartbeat_s = now
        self.vehicle.heartbeats += 1
        self.last_rx_s = now

    def _bind(self, address: tuple[str, int] | None) -> None:
        """From now on hear only the vehicle's UDP address, and send only there."""
        assert self.vehicle is not None
        self.vehicle.address = address
        conn = self._conn
        if address is not None and self._datagrams and conn.udp_server:
            conn.clients.intersection_update({address})

    def take_states(self) -> list[VehicleState]:
        """Fresh states assembled since the last call, oldest first."""
        out, self._fresh = self._fresh, []
        return out

    def _on_motor_report(self, report: MotorReport) -> None:
        self._motor_reports.append(report)
        if report.kind == "pwm":  # the echo the runtime checks obedience against
            vehicle = self.vehicle
            assert vehicle is not None
            vehicle.motor_outputs_pwm_us = report.values
            vehicle.motor_outputs_time_s = report.t_s
            vehicle.motor_output_reports += 1
            vehicle.add_echo(vehicle.motor_echoes, (report.t_s, report.values))

    def _on_attitude_target(self, fields: tuple) -> None:
        """An ATTITUDE_TARGET from the vehicle, in wire-order fields (time_boot_ms, q[4],
        the three body rates, thrust, ...): the attitude and thrust it flies."""
        vehicle = self.vehicle
        assert vehicle is not None
        q = (fields[1], fields[2], fields[3], fields[4])
        vehicle.attitude_target = (q, fields[8])
        vehicle.attitude_targets += 1
        vehicle.add_echo(vehicle.attitude_echoes, (fields[0] / MS_PER_S, q, fields[8]))

    def _on_actuator_outputs(self, fields: tuple) -> None:
        """An ACTUATOR_OUTPUT_STATUS from the vehicle, in wire-order fields (fast path)."""
        report = actuator_output_report(fields)
        if report is not None:
            self._on_motor_report(report)

    def _on_esc_status_frame(self, frame: bytes | bytearray) -> None:
        decoded = esc_status_from_frame(frame)
        if decoded is None:
            self.stats.bad_packets += 1
        elif self.vehicle is not None and decoded[0] == self.vehicle.system_id:
            self._motor_reports.append(decoded[1])

    def take_motor_reports(self) -> list[MotorReport]:
        """Motor-output reports (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS)
        received since the last call, in arrival order."""
        out, self._motor_reports = self._motor_reports, []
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
        if now >= self._heartbeat_due_s and self._heartbeat.poll(now) is not None:
            self.send_heartbeat()
            # Until the next deadline, polling the scheduler every loop would only say "no".
            self._heartbeat_due_s = self._heartbeat.next_deadline_s() - HEARTBEAT_SLACK_S
        self.requests.service(now)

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
        return self.requests.start_command(command, params, timeout_s=timeout_s, retries=retries)

    # ----- parameters ------------------------------------------------------------------

    def start_param_read(
        self,
        name: str,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> PendingParam:
        """Send PARAM_REQUEST_READ for ``name`` (by name, index -1) and return its
        :class:`PendingParam`; :meth:`recv` settles it, :meth:`service` resends it."""
        return self.requests.start_param_read(name, timeout_s=timeout_s, retries=retries)

    def read_param(
        self,
        name: str,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> float:
        """Read a parameter and wait for its value (as PARAM_VALUE's float carries it);
        :class:`ParamTimeoutError` after every retry."""
        return self._wait_param(self.start_param_read(name, timeout_s=timeout_s, retries=retries))

    def _wait_param(self, pending: PendingParam) -> float:
        """Receive until ``pending`` settles; its value, or its error raised."""
        while pending.pending:
            self.recv(min(0.01, pending.timeout_s))
            self.service()
        if pending.error is not None:
            raise pending.error
        assert pending.value is not None
        return pending.value

    def set_param(
        self,
        name: str,
        value: float,
        *,
        timeout_s: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> float:
        """PARAM_SET ``name`` to ``value`` (REAL32) and read it back: the vehicle's
        PARAM_VALUE answer (or, if that is lost, a PARAM_REQUEST_READ's). Returns the value
        read back; :class:`ParamTimeoutError` without one, :class:`ParamMismatchError` when
        the vehicle kept another value (a refusal or a clamp)."""
        pending = self.requests.start_param_set(name, value, timeout_s=timeout_s, retries=retries)
        read = self._wait_param(pending)
        # PARAM_VALUE carries a float32: compare at its precision
        if abs(read - value) > PARAM_FLOAT_TOLERANCE * max(1.0, abs(value)):
            raise ParamMismatchError(
                name, f"{name}: set to {value:g}, the vehicle reads back {read:g}"
            )
        return read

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
        q = frames.quat_nwu_flu_to_ned_frd(attitude_nwu_flu).tolist()
        rates = frames.flu_to_frd(rate_flu_rad_s).tolist()
        thrust = float(thrust_norm)
        thrust = 0.0 if thrust < 0.0 else (1.0 if thrust > 1.0 else thrust)
        time_ms = int(time_s * MS_PER_S) & 0xFFFFFFFF
        if self._fast_sending():
            # Wire order: time_boot_ms, q, rates, thrust, target system, component, type_mask.
            self._send_frame(
                self._attitude_encoder.frame(
                    self._mav.seq, time_ms, *q, *rates, thrust, system, component, 0
                )
            )
            return
        self._send(
            self._mav.set_attitude_target_encode(
                time_ms, system, component, 0, q, rates[0], rates[1], rates[2], thrust
            )
        )

    def send_actuator_controls(
        self,
        time_s: float,
        motor_commands: np.ndarray | Sequence[float],
        armed: bool,
        lockstep: bool,
    ) -> None:
        """HIL_ACTUATOR_CONTROLS: controls[0..3] the 0..1 motor commands in PX4 order."""
        values = (
            motor_commands.tolist() if isinstance(motor_commands, np.ndarray) else motor_commands
        )
        cmds = [0.0 if c < 0.0 else (1.0 if c > 1.0 else float(c)) for c in values[:MOTOR_COUNT]]
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        flags = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
        time_us = int(time_s * US_PER_S)
        if self._fast_sending() and len(cmds) == MOTOR_COUNT:
            # Wire order: time_usec, flags, controls[16], mode; the unused controls are 0.
            self._send_frame(
                self._actuator_encoder.frame(self._mav.seq, time_us, flags, *cmds, *_IDLE_12, mode)
            )
            return
        controls = cmds + [0.0] * (HIL_CONTROLS_COUNT - len(cmds))
        self._send(self._mav.hil_actuator_controls_encode(time_us, controls, mode, flags))

    def send_named_values(self, time_boot_ms: int, values: list[tuple[str, float]]) -> None:
        """One NAMED_VALUE_FLOAT per (name, value): names of at most 10 characters, for a
        ground station to plot."""
        for name, value in values:
            self._send(self._mav.named_value_float_encode(time_boot_ms, name.encode(), value))

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """A STATUSTEXT for the vehicle and ground stations (50 characters at most)."""
        self._send(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

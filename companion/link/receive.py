"""The link's receive path and the state every frame writes.

:class:`LinkReceiver` reads what the vehicle sends: over UDP whole datagrams straight from the
socket, the control loop's telemetry (ATTITUDE, LOCAL_POSITION_NED and the setpoint echoes
ACTUATOR_OUTPUT_STATUS and ATTITUDE_TARGET) decoded inline from MAVLink v2 frames, the rest
through pymavlink; on a stream link (serial, TCP) everything through pymavlink. Each frame is
checked (CRC, the vehicle's system, component and UDP address), counted (:class:`~companion.link.stats.LinkStats`),
logged, and written where the runtime reads it: the states assembled in the paper's frames
(:meth:`LinkReceiver.take_states`), the motor-output reports
(:meth:`LinkReceiver.take_motor_reports`), what the heartbeats and echoes say
(:attr:`LinkReceiver.vehicle`), the acknowledgements and parameter values (to
:class:`~companion.link.requests.Requests`). Malformed or unknown input is counted and
dropped; it never raises. :class:`~companion.link.transport.Link` adds the sending side.
"""

from __future__ import annotations

import math
import select
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from companion.flightlog import FlightLog
from companion.link.messages import PARSE_ERRORS, known_message
from companion.link.motor_reports import (
    MOTOR_REPORT_TYPES,
    MotorReport,
    actuator_output_report,
    esc_status_report,
    motor_report_from_message,
)
from companion.link.requests import Requests
from companion.link.stats import LinkStats
from companion.link.telemetry import MS_PER_S, TelemetryAssembler
from companion.link.vehicle_info import VehicleInfo, is_vehicle_heartbeat
from companion.state import VehicleState
from companion.wire import (
    ESC_STATUS,
    INCOMPAT_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    V2_CHECKSUM_LEN,
    V2_HEADER_LEN,
    FastFrame,
    frame_size,
    next_magic,
    x25_crc,
)

mavlink = mavutil.mavlink

MAX_MESSAGES_PER_RECV = 64
"""Bound on how many buffered messages one :meth:`Link.drain` call handles."""
MAX_DATAGRAMS_PER_PUMP = 64
"""Bound on how many waiting datagrams of the vehicle's one :meth:`Link.pump` call handles."""
MAX_FOREIGN_PER_PUMP = 4096
"""Bound on how many datagrams from other addresses one :meth:`Link.pump` call drops unread
(a few microseconds each): a flood is shed at the rate it comes, not 64 a pump, so the
socket's buffer never fills and drops the vehicle's."""
UDP_MAX_DATAGRAM = 65535
RECENT_DATAGRAMS = 4
"""How many of the vehicle's last datagrams a repeat is looked for among (lock-step): MAVLink's
sequence number, one per frame and wrapping at 256, makes any two sends this close differ."""


class LinkReceiver:
    """The receive half of a :class:`~companion.link.transport.Link` (see the module
    docstring)."""

    def __init__(
        self,
        conn: Any,
        stats: LinkStats,
        requests: Requests,
        *,
        log: FlightLog | None,
        clock: Callable[[], float],
        wall: Callable[[], float],
        signed: bool,
    ) -> None:
        """Receive on the open pymavlink connection ``conn``; ``stats`` is counted into,
        acknowledgements and parameter values go to ``requests``; ``signed``: every frame
        through pymavlink's decode (which checks the signature)."""
        self._conn = conn
        self._mav = conn.mav
        self._datagrams = isinstance(conn, mavutil.mavudp)
        self.log = log
        self.clock = clock
        self.wall = wall
        self.stats = stats
        self.telemetry = TelemetryAssembler()
        self.vehicle: VehicleInfo | None = None
        self.requests = requests
        """The commands and parameter reads and writes in flight."""
        self.last_rx_s = -math.inf
        self._datagram_address: tuple[str, int] | None = None
        """The sender of the datagram being handled (None on a stream link)."""
        self._fresh: list[VehicleState] = []
        self._motor_reports: list[MotorReport] = []
        # The fast path: datagrams straight from the socket, the loop's messages framed here.
        self._sock = self._conn.port if self._datagrams else None
        self._poller: Any = None
        if self._sock is not None:
            self._poller = select.poll()
            self._poller.register(self._sock.fileno(), select.POLLIN)
        self._inbox: deque[Any] = deque()
        self.lockstep = False
        """Lock-step (set by the runtime): a datagram equal to one of the vehicle's last few
        is dropped (a step's telemetry sent again for a setpoint sent again), and
        :meth:`pump` ends with the datagram that completes a state, so that what the control
        loop has read when it ticks never depends on how fast the datagrams came."""
        self._recent: deque[bytes] = deque(maxlen=RECENT_DATAGRAMS)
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
        # ESC_STATUS, which the dialect lacks: framed here whatever its rate, so that it is
        # decoded once (pymavlink would give it as an unknown message)
        self._fast_rx[ESC_STATUS.id] = (
            ESC_STATUS.struct,
            ESC_STATUS.size,
            ESC_STATUS.extra_byte,
            self._on_esc_status_fields,
            "ESC_STATUS",
        )
        self._signed = signed
        if signed:
            # The fast path takes only unsigned frames: on a signed link every frame goes
            # through pymavlink, whose decode asks the signing check.
            self._fast_rx = {}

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
        stop_at_state = self.lockstep
        while ready and datagrams < MAX_DATAGRAMS_PER_PUMP and shed < MAX_FOREIGN_PER_PUMP:
            data = self._read_datagram()
            if data is None:
                break
            if data:
                datagrams += 1
                handled += self._process_datagram(data, None)
                if stop_at_state and self._fresh:
                    break
                ready = poll(0)
            else:  # another address's, dropped unread: read on (EAGAIN ends the loop)
                shed += 1
        return handled

    def _read_datagram(self) -> bytes | None:
        """The next datagram (empty when it came from an address other than the vehicle's,
        counted in ``stats.foreign_address``, or repeats a recent one while
        :attr:`lockstep`); None when nothing is waiting."""
        conn = self._conn
        try:
            data, address = self._sock.recvfrom(UDP_MAX_DATAGRAM)
        except OSError:  # nothing waiting (EAGAIN), or ICMP refused from a dead peer
            return None
        vehicle = self.vehicle
        if vehicle is not None and vehicle.address is not None and address != vehicle.address:
            self.stats.foreign_address += 1
            return b""
        if self.lockstep:
            recent = self._recent
            if data in recent:
                self.stats.repeats += 1
                return b""
            recent.append(data)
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
        except PARSE_ERRORS:
            return None
        if msg is None:
            return None
        msg = known_message(msg, self._signed)
        if msg is None:
            return None
        try:
            self._handle(msg, msg.get_type(), now)
        except PARSE_ERRORS:
            return None
        return msg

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
        except PARSE_ERRORS:
            self.stats.bad_packets += 1
            return None
        except OSError:
            return None
        if msg is None:
            return None
        known = known_message(msg, self._signed)
        if known is None:
            self.stats.bad_packets += 1
            return None
        self.stats.received += 1
        now = self.clock()
        if self.log is not None:
            self.log.packet(msg.get_msgbuf(), self.wall(), now)
        msg = known
        try:
            self._handle(msg, msg.get_type(), now)
        except PARSE_ERRORS:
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

    def _on_esc_status_fields(self, fields: tuple) -> None:
        """An ESC_STATUS from the vehicle, in wire-order fields (fast path: time_usec,
        rpm[4], voltage[4], current[4], index)."""
        report = esc_status_report(fields[13], fields[0], fields[1:5])
        if report is not None:
            self._on_motor_report(report)

    def take_motor_reports(self) -> list[MotorReport]:
        """Motor-output reports (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS)
        received since the last call, in arrival order."""
        out, self._motor_reports = self._motor_reports, []
        return out

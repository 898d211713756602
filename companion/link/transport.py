"""The transport: a pymavlink connection speaking for the companion (its identity, heartbeat,
commands, parameters and setpoints); the receive path is :mod:`companion.link.receive`."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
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
    MOTOR_COUNT,
    US_PER_S,
)
from companion.link.receive import LinkReceiver
from companion.link.requests import Requests
from companion.link.resend import PendingCommand, PendingParam
from companion.link.stats import LinkStats
from companion.link.telemetry import MS_PER_S
from companion.link.vehicle_info import VehicleInfo
from companion.scheduler import DeadlineScheduler
from companion.signing import LinkSigning
from companion.wire import (
    FrameEncoder,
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
MS_PER_S_INT = 1000


PARAM_FLOAT_TOLERANCE = 1e-6
"""Relative difference a PARAM_VALUE (float32) may have from the value set."""


HIL_CONTROLS_COUNT = 16
_IDLE_12 = (0.0,) * (HIL_CONTROLS_COUNT - MOTOR_COUNT)


class Link(LinkReceiver):
    """A pymavlink connection with the companion's identity, commands and setpoints; what it
    receives is handled by :class:`~companion.link.receive.LinkReceiver`."""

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
        stats = LinkStats()
        requests = Requests(self._mav, self._send, self._target, clock, stats)
        super().__init__(
            self._conn, stats, requests, log=log, clock=clock, wall=wall, signed=signing is not None
        )
        self._heartbeat = DeadlineScheduler(heartbeat_period_s)
        self._heartbeat_due_s = -math.inf
        self.params = self.requests.params
        """Every parameter value the vehicle sent (PARAM_VALUE), by name."""
        self._mav.set_send_callback(self._on_send)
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
        time_ms = round(time_s * MS_PER_S) & 0xFFFFFFFF  # int() can fall a ms short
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

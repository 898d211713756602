"""The server's answers to commands, parameter requests and TIMESYNC: what
:class:`~sitl.server.mavlink_server.MavlinkServer` dispatches beyond the setpoints (which its
loop applies itself, they pace the lock-step)."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from sitl import fc as fcm
from sitl.fc import Result, Severity
from sitl.server.commands import (
    execute,
    param_name,
    param_value,
    requested_param_name,
    timesync_reply,
)
from sitl.server.config import ServerStats
from sitl.server.endpoint import COMPONENT_ID, SYSTEM_ID, Address, Endpoint
from sitl.server.reporter import Reporter
from sitl.server.telemetry import Telemetry
from sitl.simulation import Simulation

Handler = Callable[[Endpoint, Any, Address], None]
"""A message handler: the endpoint the message came in on, the message, its sender."""


class RequestHandlers:
    """Commands (COMMAND_LONG, COMMAND_INT), parameters (PARAM_REQUEST_LIST, _READ, PARAM_SET)
    and TIMESYNC, answered on the endpoint they came in on. ``statustext`` and
    ``flush_events`` are the server's: STATUSTEXT to every endpoint, the flight
    controller's events out."""

    def __init__(
        self,
        sim: Simulation,
        telemetry: Telemetry,
        stats: ServerStats,
        reporter: Reporter,
        statustext: Callable[[Severity, str], None],
        flush_events: Callable[[], None],
    ) -> None:
        self.sim = sim
        self.telemetry = telemetry
        self.stats = stats
        self.reporter = reporter
        self._statustext = statustext
        self._flush_events = flush_events

    def table(self) -> dict[int, Handler]:
        """The handlers by message id."""
        return {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self.command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self.command_int,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.param_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self.param_set,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self.timesync,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.ignore,
        }

    def addressed_to_us(self, msg: Any) -> bool:
        ok = msg.target_system in (0, SYSTEM_ID) and msg.target_component in (0, COMPONENT_ID)
        if not ok:
            self.stats.wrong_target += 1
            self.reporter.log(
                "target",
                f"{msg.get_type()} for {msg.target_system}/{msg.target_component} ignored "
                f"(this vehicle is {SYSTEM_ID}/{COMPONENT_ID})",
            )
        return ok

    def command_long(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.addressed_to_us(msg):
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

    def command_int(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.addressed_to_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(ep, msg, addr, msg.command, params)

    def _command(
        self, ep: Endpoint, msg: Any, addr: Address, command: int, p: tuple[float, ...]
    ) -> None:
        followups: list[Any] = []
        reply = execute(self.sim, self.telemetry, ep, command, p, followups)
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

    def param_request_list(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.addressed_to_us(msg):
            return
        for name in sorted(fcm.PARAM_SPECS):
            ep.reply(addr, param_value(self.sim, ep, name))

    def param_request_read(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.addressed_to_us(msg):
            return
        name = requested_param_name(msg.param_index, msg.param_id)
        if name is None:
            self.reporter.log(
                "param", f"PARAM_REQUEST_READ for unknown {msg.param_id!r}/{msg.param_index}"
            )
            return
        ep.reply(addr, param_value(self.sim, ep, name))

    def param_set(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.addressed_to_us(msg):
            return
        name = param_name(msg.param_id)
        reply = self.sim.fc.set_param(name, msg.param_value)
        if not reply.accepted:
            self.stats.rejected_params += 1
            if self.reporter.log("param-set", f"PARAM_SET rejected: {reply.reason}"):
                self._statustext(Severity.WARNING, reply.reason)
            if name not in fcm.PARAM_SPECS:
                return
        else:
            self._statustext(Severity.INFO, f"{name} set to {self.sim.fc.params[name]:g}")
        ep.reply(addr, param_value(self.sim, ep, name))

    def timesync(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        reply = timesync_reply(self.sim, ep, msg)
        if reply is not None:
            ep.reply(addr, reply)

    def ignore(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        return

"""What the server does with a command or a parameter request: pure apart from the reply.

:func:`execute` turns COMMAND_LONG/INT into flight-controller calls and stream changes and
returns the :class:`~sitl.fc.Reply` the server acknowledges with (PX4's result codes and
reasons); the server shell sends the ACK, the STATUSTEXT and any follow-up message.
"""

from __future__ import annotations

import math
import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from sitl import fc as fcm
from sitl.fc import FlightMode, Reply, Result
from sitl.server.endpoint import Endpoint
from sitl.server.telemetry import DEFAULT_RATES_HZ, REQUESTABLE, Telemetry
from sitl.simulation import Simulation

TIMESYNC_HAS_TARGET = "target_system" in mavlink.MAVLink_timesync_message.fieldnames
"""pymavlink >= 2.4.4x's TIMESYNC carries target ids (timesync_encode takes 4 arguments)."""
INT32_MAX = 2**31 - 1
"""MESSAGE_INTERVAL.interval_us is an int32: longer intervals cannot be reported."""


def execute(
    sim: Simulation,
    telemetry: Telemetry,
    ep: Endpoint,
    command: int,
    p: tuple[float, ...],
    followups: list[Any],
) -> Reply:
    """Carry out COMMAND_LONG/INT ``command`` with params ``p`` (param1..7) from ``ep``: the
    reply to ACK with; messages to answer with after the ACK go to ``followups``."""
    t = sim.t_s
    fc = sim.fc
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
        return set_interval(sim, ep, p[0], p[1])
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
        out = telemetry.builders[msg_id](ep)
        if out is None:
            return Reply(Result.TEMPORARILY_REJECTED, f"Message {msg_id} has no data yet")
        followups.append(out)
        return fcm.ACCEPTED
    return Reply(Result.UNSUPPORTED, f"Command {command} not supported")


def set_interval(sim: Simulation, ep: Endpoint, msg_param: float, interval_param: float) -> Reply:
    """MAV_CMD_SET_MESSAGE_INTERVAL on ``ep``: 0 the default rate, < 0 off, else the interval
    in us (at least one physics tick)."""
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
        tick_us = max(1, round(1e6 / sim.physics_rate_hz))
        interval = max(round(interval_param), tick_us)
    stream.interval_us = interval
    stream.next_due_us = sim.t_us
    ep.recompute_next_due()
    return fcm.ACCEPTED


def param_value(sim: Simulation, ep: Endpoint, name: str) -> Any:
    """PARAM_VALUE of flight-controller parameter ``name`` (REAL32, index in name order)."""
    names = sorted(fcm.PARAM_SPECS)
    return ep.mav.param_value_encode(
        name.encode(),
        float(sim.fc.params[name]),
        mavlink.MAV_PARAM_TYPE_REAL32,
        len(names),
        names.index(name),
    )


def param_name(raw: Any) -> str:
    """A MAVLink param_id (bytes or str, NUL-padded) as a name."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00")


def requested_param_name(param_index: int, param_id: Any) -> str | None:
    """The parameter PARAM_REQUEST_READ asks for (by index when >= 0, else by name); None
    when there is no such parameter."""
    names = sorted(fcm.PARAM_SPECS)
    if param_index >= 0:
        return names[param_index] if param_index < len(names) else None
    name = param_name(param_id)
    return name if name in fcm.PARAM_SPECS else None


def timesync_reply(sim: Simulation, ep: Endpoint, msg: Any) -> Any:
    """The answer to a TIMESYNC request (tc1 == 0) as PX4's MavlinkTimesync gives it: tc1 =
    our clock in ns, ts1 echoed, addressed to the sender where the dialect has target ids;
    None for anything else (a reply to someone's request)."""
    if msg.tc1 != 0:
        return None
    now_ns = sim.t_us * 1000
    if TIMESYNC_HAS_TARGET:
        return ep.mav.timesync_encode(now_ns, msg.ts1, msg.get_srcSystem(), msg.get_srcComponent())
    return ep.mav.timesync_encode(now_ns, msg.ts1)

"""The SITL's MAVLink server: a simulated PX4 quadrotor answering on UDP.

The pure simulation (:mod:`sitl.simulation`) apart from the shell around it:

- :mod:`sitl.server.mavlink_server`: :class:`MavlinkServer`, the run loop (real time or
  lock-step), receiving and dispatching messages, setpoints, STATUSTEXT;
- :mod:`sitl.server.handlers`: the answers to commands, parameter requests and TIMESYNC;
- :mod:`sitl.server.endpoint`: the UDP endpoints, their peers and stream rates;
- :mod:`sitl.server.clock`: :class:`RealtimeClock`, wall time to physics ticks;
- :mod:`sitl.server.lockstep`: :class:`Lockstep`, the lock-step pacing policy (when the
  clock stands, when it free-runs, what a setpoint sent again is);
- :mod:`sitl.server.arrivals`: when each datagram arrived (the kernel's stamp), every
  datagram waiting in arrival order;
- :mod:`sitl.server.decode`: one frame decoded, or its drop counted and logged;
- :mod:`sitl.server.commands`: what a command or parameter request does;
- :mod:`sitl.server.telemetry`: the messages the server sends about the simulation;
- :mod:`sitl.server.config`: :class:`ServerConfig` and :class:`ServerStats`;
- :mod:`sitl.server.reporter`: rate-limited log lines.

The MAVLink framing is :mod:`companion.wire`'s, shared with the companion. The public names
stay importable from ``sitl.server``.
"""

from __future__ import annotations

from sitl.errors import ServerError
from sitl.server.clock import MAX_CATCH_UP_S, RealtimeClock
from sitl.server.config import (
    DEFAULT_LOCKSTEP_RATE_HZ,
    DEFAULT_LOCKSTEP_TIMEOUT_S,
    ServerConfig,
    ServerStats,
)
from sitl.server.endpoint import COMPONENT_ID, SYSTEM_ID, EndpointSpec, parse_endpoint
from sitl.server.mavlink_server import MavlinkServer
from sitl.server.telemetry import DEFAULT_RATES_HZ, MOTOR_OUTPUT_STREAMS
from sitl.simulation import DEFAULT_FC_RATE_HZ, Simulation

__all__ = [
    "COMPONENT_ID",
    "DEFAULT_FC_RATE_HZ",
    "DEFAULT_LOCKSTEP_RATE_HZ",
    "DEFAULT_LOCKSTEP_TIMEOUT_S",
    "DEFAULT_RATES_HZ",
    "MAX_CATCH_UP_S",
    "MOTOR_OUTPUT_STREAMS",
    "SYSTEM_ID",
    "EndpointSpec",
    "MavlinkServer",
    "RealtimeClock",
    "ServerConfig",
    "ServerError",
    "ServerStats",
    "Simulation",
    "parse_endpoint",
]

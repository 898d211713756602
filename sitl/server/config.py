"""How the server runs (:class:`ServerConfig`) and what it counted (:class:`ServerStats`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.signing import SigningCounters
from sitl.errors import ServerError
from sitl.server.endpoint import EndpointSpec

DEFAULT_LOCKSTEP_RATE_HZ = 250.0
DEFAULT_LOCKSTEP_TIMEOUT_S = 5.0
"""Long enough that a client slowed by a loaded machine never sees the clock free-run (the
clock stands still meanwhile, so waiting costs no simulated time); short enough that the
failsafe of a client that died still plays out soon."""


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
    expect 0); ``signing``: signed frames accepted and frames rejected by kind;
    ``first_frame_s``, ``first_flown_s``: see the fields.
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
    lockstep_retransmissions: int = 0
    """Lock-step setpoints sent again by a client whose telemetry was late or lost, answered
    without a step (see :meth:`~sitl.server.lockstep.Lockstep.is_resend`)."""
    signing: SigningCounters = field(default_factory=SigningCounters)
    first_frame_s: dict[int, float] = field(default_factory=dict)
    """Vehicle time of the first command, parameter write or setpoint accepted from each
    system id, s (when a third party's attack took effect)."""
    first_flown_s: dict[int, float] = field(default_factory=dict)
    """Vehicle time of the first controller cycle that flew a setpoint of each system id, s
    (a setpoint replaced by another before the next cycle is never flown)."""

    def as_dict(self) -> dict[str, Any]:
        """Every counter, for a JSON report."""
        out: dict[str, Any] = {k: v for k, v in vars(self).items() if k != "signing"}
        out["signing"] = self.signing.as_dict()
        return out

"""Requests resent on timeout until settled: COMMAND_LONG and PARAM_REQUEST_READ."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from pymavlink import mavutil

from companion.link.errors import CommandError, ParamTimeoutError

mavlink = mavutil.mavlink


class _Due(Enum):
    RESEND = "resend"
    EXPIRE = "expire"


@dataclass(kw_only=True)
class _Resent:
    """A request resent on timeout (``retries`` times, ``timeout_s`` apart) until settled."""

    timeout_s: float
    retries: int
    deadline_s: float
    sends: int = 1
    done: bool = False

    @property
    def pending(self) -> bool:
        """True until answered, refused or timed out."""
        return not self.done

    def poll(self, now_s: float) -> _Due | None:
        """At ``now_s``: RESEND when the deadline passed with a retry left (counted, deadline
        moved on), EXPIRE when it passed with none left, else None."""
        if now_s < self.deadline_s:
            return None
        if self.sends <= self.retries:
            self.sends += 1
            self.deadline_s = now_s + self.timeout_s
            return _Due.RESEND
        return _Due.EXPIRE


@dataclass(kw_only=True)
class PendingCommand(_Resent):
    """A COMMAND_LONG in flight: resent on timeout, settled by its COMMAND_ACK."""

    command: int
    params: tuple[float, ...]
    result: int | None = None
    error: CommandError | None = None

    @property
    def accepted(self) -> bool:
        """True once the vehicle answered MAV_RESULT_ACCEPTED."""
        return self.done and self.error is None


@dataclass(kw_only=True)
class PendingParam(_Resent):
    """A PARAM_REQUEST_READ in flight: resent on timeout, settled by a PARAM_VALUE of its name."""

    name: str
    value: float | None = None
    error: ParamTimeoutError | None = None

    @property
    def waited_s(self) -> float:
        """How long an unanswered read waits in all, s (every send's timeout)."""
        return self.timeout_s * (self.retries + 1)

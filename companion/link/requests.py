"""The link's request handshakes: a COMMAND_LONG until its COMMAND_ACK, a PARAM_REQUEST_READ
or PARAM_SET until the PARAM_VALUE of its name, each resent on timeout (:mod:`.resend`) and
settled by the answer or timed out.

The sending and the clock are the link's (:class:`companion.link.Link` owns the connection
and waits for answers); this keeps what is pending and what the answers settle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from pymavlink import mavutil

from companion.link.errors import (
    CommandError,
    CommandFailedError,
    CommandTimeoutError,
    ParamTimeoutError,
    RequestError,
    command_name,
    error_for_result,
)
from companion.link.resend import PendingCommand, PendingParam, _Due

mavlink = mavutil.mavlink

PARAM_ID_LEN = 16
"""PARAM_REQUEST_READ and PARAM_VALUE carry names of 16 characters at most."""
PARAM_INDEX_BY_NAME = -1
"""PARAM_REQUEST_READ's param_index that asks by name."""


class _ResendCounter(Protocol):
    command_resends: int


class Requests:
    """The commands and parameter reads and writes in flight on one link.

    Args:
        mav: the connection's pymavlink ``MAVLink`` object (its encoders and our system id).
        send: sends one encoded message.
        target: the vehicle's (system id, component id); raises before a heartbeat.
        clock: the link's clock, s.
        stats: where resends are counted (``command_resends``).
    """

    def __init__(
        self,
        mav: Any,
        send: Callable[[Any], None],
        target: Callable[[], tuple[int, int]],
        clock: Callable[[], float],
        stats: _ResendCounter,
    ) -> None:
        self._mav = mav
        self._send = send
        self._target = target
        self._clock = clock
        self._stats = stats
        self._pending: dict[int, PendingCommand] = {}
        self._pending_params: dict[str, PendingParam] = {}
        self.params: dict[str, float] = {}
        """Every parameter value the vehicle sent (PARAM_VALUE), by name."""

    # ----- commands ----------------------------------------------------------------------

    def _send_command(self, command: int, params: tuple[float, ...], confirmation: int) -> None:
        system, component = self._target()
        self._send(self._mav.command_long_encode(system, component, command, confirmation, *params))

    def start_command(
        self, command: int, params: Sequence[float], *, timeout_s: float, retries: int
    ) -> PendingCommand:
        """Send a COMMAND_LONG and return its :class:`PendingCommand`. Unused params go as
        NaN, as the spec wants; a command still pending under the same id is superseded."""
        if len(params) > 7:
            raise RequestError("COMMAND_LONG has 7 params")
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
            deadline_s=self._clock() + timeout_s,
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

    def on_ack(self, msg: Any, now: float) -> None:
        """A COMMAND_ACK from the vehicle: settles its command (IN_PROGRESS waits longer)."""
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

    # ----- parameters --------------------------------------------------------------------

    def _new_param(self, name: str, timeout_s: float, retries: int) -> PendingParam:
        if not name or len(name) > PARAM_ID_LEN:
            raise RequestError(f"a parameter name has 1 to {PARAM_ID_LEN} characters: {name!r}")
        pending = PendingParam(
            name=name, timeout_s=timeout_s, retries=retries, deadline_s=self._clock() + timeout_s
        )
        self._pending_params[name] = pending
        return pending

    def start_param_read(self, name: str, *, timeout_s: float, retries: int) -> PendingParam:
        """Send PARAM_REQUEST_READ for ``name`` (by name, index -1) and return its
        :class:`PendingParam`."""
        pending = self._new_param(name, timeout_s, retries)
        self._send_param_request(name)
        return pending

    def start_param_set(
        self, name: str, value: float, *, timeout_s: float, retries: int
    ) -> PendingParam:
        """Send PARAM_SET ``name`` to ``value`` (REAL32) and return the :class:`PendingParam`
        its PARAM_VALUE answer settles (resent as PARAM_REQUEST_READ if that is lost)."""
        pending = self._new_param(name, timeout_s, retries)
        system, component = self._target()
        self._send(
            self._mav.param_set_encode(
                system, component, name.encode("ascii"), float(value), mavlink.MAV_PARAM_TYPE_REAL32
            )
        )
        return pending

    def _send_param_request(self, name: str) -> None:
        system, component = self._target()
        self._send(
            self._mav.param_request_read_encode(
                system, component, name.encode("ascii"), PARAM_INDEX_BY_NAME
            )
        )

    def on_param_value(self, msg: Any) -> None:
        """A PARAM_VALUE from the vehicle: kept in :attr:`params`, settles its read."""
        name = str(msg.param_id).rstrip("\0")
        value = float(msg.param_value)
        self.params[name] = value
        pending = self._pending_params.pop(name, None)
        if pending is not None:
            pending.done = True
            pending.value = value

    # ----- timeouts ----------------------------------------------------------------------

    def service(self, now: float) -> None:
        """Resend or time out what is pending at ``now``."""
        if self._pending_params:
            self._service_params(now)
        if not self._pending:
            return
        for pending in list(self._pending.values()):
            due = pending.poll(now)
            if due is _Due.RESEND:
                self._stats.command_resends += 1
                self._send_command(pending.command, pending.params, pending.sends - 1)
            elif due is _Due.EXPIRE:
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

    def _service_params(self, now: float) -> None:
        for pending in list(self._pending_params.values()):
            due = pending.poll(now)
            if due is _Due.RESEND:
                self._stats.command_resends += 1
                self._send_param_request(pending.name)
                continue
            if due is None:
                continue
            pending.done = True
            pending.error = ParamTimeoutError(
                pending.name,
                f"PARAM_REQUEST_READ {pending.name}: no PARAM_VALUE after {pending.sends} "
                f"sends of {pending.timeout_s:g} s",
            )
            del self._pending_params[pending.name]

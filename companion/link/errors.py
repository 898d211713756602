"""The link's error tree and the names of commands and results."""

from __future__ import annotations

from pymavlink import mavutil

from companion.errors import CompanionError

mavlink = mavutil.mavlink


class LinkError(CompanionError, RuntimeError):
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


class ParamTimeoutError(LinkError):
    """No PARAM_VALUE for a PARAM_REQUEST_READ after every retry; ``name`` says which."""

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        super().__init__(message)


class ParamMismatchError(ParamTimeoutError):
    """A parameter the vehicle reads back with another value than the one set."""


class RequestError(LinkError, ValueError):
    """A request the link cannot send (too many COMMAND_LONG params, a bad parameter name)."""


class UnknownAutopilotError(LinkError, ValueError):
    """An autopilot choice other than auto, px4 or ardupilot."""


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

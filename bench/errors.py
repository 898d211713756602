"""Typed errors of the motor bench: every failure a user can meet has its own class."""

from __future__ import annotations


class BenchError(Exception):
    """Base of every error the bench raises on purpose."""


class ProtocolError(BenchError):
    """A line from the other end does not follow the rig protocol."""


class FramingError(ProtocolError):
    """A line is not framed as ``$BODY*HH``: garbage, non-ASCII bytes or an overlong line."""


class TruncatedLineError(FramingError):
    """A line starts like a frame but ends before its checksum (``*HH``)."""


class ChecksumError(FramingError):
    """A framed line whose checksum does not match its body."""


class UnknownMessageError(ProtocolError):
    """A well framed line whose message type this protocol does not define."""


class MalformedMessageError(ProtocolError):
    """A known message type with the wrong number of fields or a field out of range."""


class LinkError(BenchError):
    """The serial link cannot be used: not opened, lost, or the board never answered."""


class PortLostError(LinkError):
    """The serial port went away (cable unplugged, device closed) while in use."""


class HandshakeError(LinkError):
    """The board did not send READY / VER in time, or speaks another protocol version."""


class BoardError(BenchError):
    """The board refused a command (``ERR,<code>,<detail>``)."""

    def __init__(self, code: str, detail: str) -> None:
        self.code = code
        self.detail = detail
        super().__init__(f"board refused: {code} {detail}".strip())


class WatchdogTrippedError(BenchError):
    """The board's watchdog stopped the motor because the host went quiet for 500 ms."""


class SamplesLateError(BenchError):
    """The board stopped streaming samples (none within the sample timeout)."""


class StuckSensorError(BenchError):
    """A force sensor reports the very same ADC count for too long while a motor runs."""


class LimitError(BenchError):
    """A PWM, thrust or current limit was reached; the motor was stopped."""


class ArmingRefusedError(BenchError):
    """The user did not confirm arming."""


class TerminatedError(BenchError):
    """The process received SIGTERM; the motor was stopped."""


class CalibrationError(BenchError):
    """A sensor calibration or fit cannot be made from the data (too few points, bad file)."""


class SweepFileError(BenchError):
    """A sweep log or manifest is missing, inconsistent or would be overwritten."""

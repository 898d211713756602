"""What pymavlink's decode gives, as the link's receive path takes it: the errors it raises
on garbage, and which decoded messages are handled (ESC_STATUS, which the dialect lacks,
decoded here)."""

from __future__ import annotations

import struct
from typing import Any

from pymavlink import mavutil

from companion.link.motor_reports import _ESC_STATUS_UNKNOWN, esc_status_message

mavlink = mavutil.mavlink

PARSE_ERRORS = (
    mavlink.MAVError,
    struct.error,
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    UnicodeDecodeError,
    AttributeError,
)
"""What pymavlink raises on garbage; caught so bad input never stops the companion."""


def known_message(msg: Any, signed: bool) -> Any | None:
    """A message pymavlink decoded, as the receiver handles it; None for one it does not:
    garbage or an unknown message. ESC_STATUS, which the dialect lacks and pymavlink hence
    passes on unchecked as an unknown message, comes back decoded (checksum checked) as an
    :class:`~companion.link.motor_reports.EscStatusMessage`; on a ``signed`` link it is
    refused, as pymavlink checks no signature of an unknown message."""
    mtype = msg.get_type()
    if mtype == _ESC_STATUS_UNKNOWN:
        return None if signed else esc_status_message(msg.get_msgbuf())
    if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
        return None
    return msg

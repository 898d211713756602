"""One received MAVLink frame decoded by an endpoint's parser, or dropped: bad, unsigned or
unknown frames are counted in :class:`~sitl.server.config.ServerStats` and logged, never
raised (the server keeps serving whatever it is sent)."""

from __future__ import annotations

import os
from struct import error as struct_error
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from sitl.server.config import ServerStats
from sitl.server.endpoint import Address
from sitl.server.reporter import Reporter

SIGNATURE_ERROR = "Invalid signature"
"""pymavlink's MAVError text for a frame its signing check refused."""
MAVLINK2_MAGIC = 0xFD


def decode_frame(
    parser: mavlink.MAVLink, frame: bytearray, addr: Address, stats: ServerStats, reporter: Reporter
) -> Any:
    """The message in ``frame`` from ``addr``, or None (bad, unsigned or unknown: counted and
    logged)."""
    try:
        msg = parser.decode(frame)
    except mavlink.MAVError as exc:
        if str(exc) == SIGNATURE_ERROR:
            # counted by kind in stats.signing
            reporter.log(
                "signing", f"frame from {addr[0]}:{addr[1]} dropped: {_signing_kinds(stats)}"
            )
            return None
        stats.bad_frames += 1
        reporter.log("bad-frame", f"bad frame from {addr[0]}:{addr[1]} dropped: {exc}")
        return None
    except (struct_error, ValueError, TypeError, IndexError, UnicodeDecodeError) as exc:
        stats.bad_frames += 1
        reporter.log("bad-frame", f"undecodable frame from {addr[0]}:{addr[1]} dropped: {exc!r}")
        return None
    stats.messages += 1
    if isinstance(msg, mavlink.MAVLink_unknown):
        stats.unknown_messages += 1
        v2 = frame[0] == MAVLINK2_MAGIC
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16) if v2 else frame[5]
        reporter.log("unknown", f"unknown message id {msg_id} from {addr[0]}:{addr[1]} ignored")
        return None
    return msg


def _signing_kinds(stats: ServerStats) -> str:
    c = stats.signing
    return (
        f"unsigned or wrongly signed (so far {c.unsigned} unsigned, "
        f"{c.bad_signature} bad signatures, {c.replay} replays)"
    )

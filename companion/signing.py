"""MAVLink 2 message signing shared by the companion and the SITL.

The secret is 32 bytes, kept in a file as 64 hexadecimal digits (surrounding whitespace
ignored) that only its owner may read: :func:`load_key` refuses a file any group or other
user can access. :func:`write_key` creates such a file.

:class:`LinkSigning` attaches the secret to one pymavlink ``MAVLink`` object: outgoing frames
are signed (the timestamp starts from the wall clock passed in, in the MAVLink signing units
of 10 microseconds since 2015-01-01 UTC), incoming frames must carry a valid signature and a
timestamp newer than the last one accepted from the same (link id, system, component)
stream. Every rejected frame is counted by kind in :class:`SigningCounters`:

- ``unsigned``: no signature, and the message is not one the caller allows unsigned;
- ``bad_signature``: the signature does not match the secret;
- ``replay``: a valid signature with a timestamp already seen (or more than a minute older
  than the link's clock for a stream not seen before), i.e. a captured frame sent again.

The check replaces pymavlink's, which records a frame's timestamp before it checks the
signature, so one forged frame with a future timestamp would make every genuine frame of
that stream look like a replay; here (as in the MAVLink C library) only a frame whose
signature is valid moves a stream's timestamp on.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from companion.errors import CompanionError

KEY_BYTES = 32
KEY_HEX_DIGITS = 2 * KEY_BYTES
SIGNATURE_BYTES = 6
"""The truncated SHA-256 at the end of a signed frame."""
SIGNATURE_BLOCK_BYTES = 13
"""link id (1) + timestamp (6) + signature (6)."""
SIGNING_EPOCH_UNIX_S = 1420070400
"""2015-01-01 00:00:00 UTC, the origin of MAVLink signing timestamps."""
TIMESTAMP_UNITS_PER_S = 100_000
"""Signing timestamps count 10 microsecond units."""
NEW_STREAM_MAX_AGE = 60 * TIMESTAMP_UNITS_PER_S
"""A stream not seen before is accepted if at most one minute behind the link's clock (the
MAVLink signing specification's rule, as pymavlink and the C library apply it)."""
PRIVATE_MODE_MASK = stat.S_IRWXG | stat.S_IRWXO
_TIMESTAMP = struct.Struct("<IH")


class SigningKeyError(CompanionError):
    """A signing key file is missing, malformed or readable by others."""


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte secret in ``path`` (64 hexadecimal digits, owner-only permissions)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_text(encoding="ascii")
    except FileNotFoundError as exc:
        raise SigningKeyError(f"signing key {p}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise SigningKeyError(
            f"signing key {p}: expected {KEY_HEX_DIGITS} hexadecimal digits"
        ) from exc
    except OSError as exc:
        raise SigningKeyError(f"signing key {p}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(mode):
        raise SigningKeyError(f"signing key {p}: not a regular file")
    if mode & PRIVATE_MODE_MASK:
        raise SigningKeyError(
            f"signing key {p}: permissions {stat.filemode(mode)} let group or others read it; "
            f"run: chmod 600 {p}"
        )
    return parse_key(text, str(p))


def parse_key(text: str, where: str = "signing key") -> bytes:
    """The secret from its 64-hexadecimal-digit text; :class:`SigningKeyError` otherwise."""
    digits = text.strip()
    if len(digits) != KEY_HEX_DIGITS:
        raise SigningKeyError(
            f"{where}: expected {KEY_HEX_DIGITS} hexadecimal digits, found {len(digits)} characters"
        )
    try:
        return bytes.fromhex(digits)
    except ValueError as exc:
        raise SigningKeyError(f"{where}: not hexadecimal") from exc


def write_key(path: str | os.PathLike[str], secret: bytes) -> None:
    """Create ``path`` (which must not exist) holding ``secret``, readable by its owner only."""
    if len(secret) != KEY_BYTES:
        raise SigningKeyError(f"a signing key is {KEY_BYTES} bytes, got {len(secret)}")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror or exc}") from exc
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(secret.hex() + "\n")


def signing_timestamp(unix_time_s: float) -> int:
    """The MAVLink signing timestamp (10 us units since 2015-01-01) of a Unix time."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def frame_signature(secret: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte signature of a signed frame: SHA-256(secret + frame up to the timestamp)."""
    return hashlib.sha256(secret + frame_without_signature).digest()[:SIGNATURE_BYTES]


@dataclass
class SigningCounters:
    """Signed frames accepted and frames rejected, by kind."""

    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replay: int = 0

    @property
    def rejected(self) -> int:
        """Every rejected frame."""
        return self.unsigned + self.bad_signature + self.replay

    def as_dict(self) -> dict[str, int]:
        """The counters for a JSON report."""
        return asdict(self)


class LinkSigning:
    """Signing of one pymavlink ``MAVLink`` link (see the module docstring).

    Args:
        secret: the 32-byte shared secret.
        allow_unsigned: message ids accepted without a signature (MAVLink suggests at most
            RADIO_STATUS); none by default.
    """

    def __init__(self, secret: bytes, *, allow_unsigned: frozenset[int] = frozenset()) -> None:
        if len(secret) != KEY_BYTES:
            raise SigningKeyError(f"a signing key is {KEY_BYTES} bytes, got {len(secret)}")
        self.secret = bytes(secret)
        self.allow_unsigned = allow_unsigned
        self.counters = SigningCounters()
        self._signed_rejected_pending = False

    def attach(
        self, mav: Any, *, link_id: int, unix_time_s: float, sign_outgoing: bool = True
    ) -> None:
        """Sign ``mav``'s outgoing frames (if ``sign_outgoing``) with ``link_id`` and check
        its incoming ones; the timestamp starts at ``unix_time_s``."""
        if not 0 <= link_id <= 255:
            raise SigningKeyError(f"signing link id must be 0..255, got {link_id}")
        signing = mav.signing
        signing.secret_key = self.secret
        signing.sign_outgoing = sign_outgoing
        signing.link_id = link_id
        signing.timestamp = signing_timestamp(unix_time_s)
        signing.allow_unsigned_callback = self._allow_unsigned
        # pymavlink's decode calls self.check_signature: the instance attribute takes over
        mav.check_signature = self._checker(mav)

    def _checker(self, mav: Any) -> Callable[[bytearray, int, int], bool]:
        def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            return self.check(mav.signing, bytes(msgbuf), src_system, src_component)

        return check_signature

    def check(self, signing: Any, frame: bytes, src_system: int, src_component: int) -> bool:
        """True for a signed ``frame`` with a valid, fresh signature; counts a rejection."""
        expected = frame_signature(self.secret, frame[:-SIGNATURE_BYTES])
        if not hmac.compare_digest(expected, frame[-SIGNATURE_BYTES:]):
            self.counters.bad_signature += 1
            self._signed_rejected_pending = True
            return False
        link_id = frame[-SIGNATURE_BLOCK_BYTES]
        low, high = _TIMESTAMP.unpack(frame[-SIGNATURE_BLOCK_BYTES + 1 : -SIGNATURE_BYTES])
        timestamp = low | (high << 32)
        key = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(key)
        fresh = (
            timestamp > last
            if last is not None
            else timestamp + NEW_STREAM_MAX_AGE >= signing.timestamp
        )
        if not fresh:
            self.counters.replay += 1
            self._signed_rejected_pending = True
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        self.counters.accepted += 1
        return True

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        # pymavlink asks this after a failed signature check too: such a frame is rejected
        # (already counted), only a frame that carries no signature may pass as unsigned
        if self._signed_rejected_pending:
            self._signed_rejected_pending = False
            return False
        if msg_id in self.allow_unsigned:
            return True
        self.counters.unsigned += 1
        return False

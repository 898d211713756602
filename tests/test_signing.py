"""MAVLink 2 signing: key files, and two pymavlink ends over real loopback UDP."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavutil

from companion import signing
from companion.signing import LinkSigning, SigningKeyError, load_key, parse_key, write_key

mavlink = mavutil.mavlink
SECRET = bytes(range(32))
OTHER_SECRET = bytes(range(1, 33))


@given(secret=st.binary(min_size=32, max_size=32))
def test_written_key_loads_back(tmp_path_factory, secret):
    path = tmp_path_factory.mktemp("k") / "key"
    write_key(path, secret)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert load_key(path) == secret


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660, 0o620])
def test_key_file_readable_by_others_is_refused_with_the_fix(tmp_path, mode):
    path = tmp_path / "key"
    write_key(path, SECRET)
    path.chmod(mode)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        load_key(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("abc", "64 hexadecimal digits"),
        ("zz" * 32, "not hexadecimal"),
        ("00" * 33, "64 hexadecimal digits"),
    ],
)
def test_malformed_key_text_is_refused(text, match):
    with pytest.raises(SigningKeyError, match=match):
        parse_key(text)


def test_missing_key_file_and_existing_target_say_so(tmp_path):
    with pytest.raises(SigningKeyError, match="no such file"):
        load_key(tmp_path / "absent")
    path = tmp_path / "key"
    write_key(path, SECRET)
    with pytest.raises(SigningKeyError, match="exists"):
        write_key(path, SECRET)


def test_key_with_surrounding_whitespace_is_accepted(tmp_path):
    path = tmp_path / "key"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("  " + SECRET.hex().upper() + "\n\n")
    assert load_key(path) == SECRET


def test_signing_timestamp_counts_10_us_since_2015():
    assert signing.signing_timestamp(signing.SIGNING_EPOCH_UNIX_S + 1.0) == 100_000
    assert signing.signing_timestamp(0.0) == 0


def _pair() -> tuple[mavutil.mavfile, mavutil.mavfile, int]:
    rx = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1)
    port = rx.port.getsockname()[1]
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    return rx, tx, port


def _heartbeat(conn: mavutil.mavfile) -> None:
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def _received(rx: mavutil.mavfile, count: int) -> list:
    out = []
    end = time.monotonic() + 2.0
    while len(out) < count and time.monotonic() < end:
        msg = rx.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            out.append(msg)
    return out


def test_signed_accepted_unsigned_wrong_key_and_replay_rejected_by_kind(tmp_path):
    rx, tx, port = _pair()
    forger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    plain = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        check = LinkSigning(SECRET)
        check.attach(rx.mav, link_id=0, unix_time_s=time.time())
        LinkSigning(SECRET).attach(tx.mav, link_id=3, unix_time_s=time.time())
        # the forger uses the genuine stream's ids and a clock far ahead: with a check that
        # recorded its timestamp before the signature, every genuine frame after it would
        # look like a replay
        LinkSigning(OTHER_SECRET).attach(forger.mav, link_id=3, unix_time_s=time.time() + 3600)
        frame = tx.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(tx.mav)
        tx.write(frame)
        _heartbeat(forger)
        _heartbeat(plain)
        tx.write(frame)  # the captured frame sent again
        _heartbeat(tx)
        msgs = _received(rx, 5)
        good = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        assert len(good) == 2 and all(m._signed for m in good)
        assert len([m for m in msgs if m.get_type() == "BAD_DATA"]) == 3
        assert check.counters.as_dict() == {
            "accepted": 2,
            "unsigned": 1,
            "bad_signature": 1,
            "replay": 1,
        }
        assert check.counters.rejected == 3
    finally:
        for c in (rx, tx, forger, plain):
            c.close()


def test_allowed_unsigned_message_passes_but_a_bad_signature_never_does(tmp_path):
    rx, tx, _ = _pair()
    try:
        check = LinkSigning(SECRET, allow_unsigned=frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT}))
        check.attach(rx.mav, link_id=0, unix_time_s=time.time())
        _heartbeat(tx)
        LinkSigning(OTHER_SECRET).attach(tx.mav, link_id=1, unix_time_s=time.time())
        _heartbeat(tx)
        msgs = _received(rx, 2)
        assert [m.get_type() for m in msgs] == ["HEARTBEAT", "BAD_DATA"]
        assert check.counters.unsigned == 0 and check.counters.bad_signature == 1
    finally:
        rx.close()
        tx.close()


def test_link_id_and_secret_length_are_checked():
    mav = mavlink.MAVLink(None, 1, 1)
    with pytest.raises(SigningKeyError, match="32 bytes"):
        LinkSigning(b"short")
    with pytest.raises(SigningKeyError, match="link id"):
        LinkSigning(SECRET).attach(mav, link_id=256, unix_time_s=0.0)

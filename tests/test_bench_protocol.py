"""The rig's line codec: round trips, framing kept apart from transport, typed errors."""

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench import protocol as p
from bench.errors import (
    ChecksumError,
    FramingError,
    MalformedMessageError,
    TruncatedLineError,
    UnknownMessageError,
)

ident = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789-_.", min_size=1, max_size=12)
opt_int = st.none() | st.integers(0, 10**6)
messages = st.one_of(
    st.builds(p.Hello, st.integers(0, 99)),
    st.just(p.Arm()),
    st.just(p.Disarm()),
    st.builds(p.Pwm, st.integers(1, 16), st.integers(p.PWM_FLOOR_US, p.PWM_CEIL_US)),
    st.builds(p.Ping, st.integers(0, 10**6)),
    st.builds(p.Stream, st.integers(0, 60000)),
    st.builds(p.Load, st.none() | st.integers(0, 100000).map(lambda g: g / 8)),
    st.builds(p.Step, st.integers(1, p.STEP_MAX_MS)),
    st.builds(p.Ready, st.integers(0, 99), ident),
    st.builds(
        p.Version,
        st.integers(0, 99),
        ident,
        st.integers(1, 16),
        st.integers(1, 8),
        st.integers(1, 10**7),
        st.integers(1, 65535),
        st.sampled_from(["", "R", "RV", "RVIT", "IT"]),
    ),
    st.builds(p.Ack, ident.map(str.upper), st.lists(ident, max_size=3).map(tuple)),
    st.builds(p.Err, ident.map(str.upper), st.text(alphabet="abc def;:.-0123", max_size=30)),
    st.builds(p.WatchdogFired, st.integers(0, 10**9)),
    st.builds(
        p.Sample,
        t_ms=st.integers(0, 10**9),
        motor=st.integers(0, 16),
        pwm_us=st.integers(0, 2200),
        adc=st.lists(st.integers(0, 1023), max_size=8).map(tuple),
        rpm=opt_int,
        voltage_mv=opt_int,
        current_ma=opt_int,
        torque_unm=opt_int,
        armed=st.booleans(),
    ),
)


@given(messages)
def test_every_message_survives_encode_then_decode(msg):
    line = p.encode(msg)
    assert line.startswith(b"$") and line.endswith(b"\n")
    assert len(line) <= p.MAX_LINE_BYTES
    assert p.decode(line) == msg


@given(st.lists(messages, min_size=1, max_size=8), st.data())
def test_framer_reassembles_lines_however_the_bytes_are_chunked(msgs, data):
    stream = b"".join(p.encode(m) for m in msgs)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    framer = p.LineFramer()
    lines = []
    start = 0
    for cut in [*cuts, len(stream)]:
        lines += framer.feed(stream[start:cut])
        start = cut
    assert [p.decode(line) for line in lines] == msgs


@given(messages, st.integers(0, 200), st.integers(1, 255))
def test_any_flipped_byte_in_the_body_is_caught(msg, where, flip):
    line = bytearray(p.encode(msg))
    body_end = line.rindex(b"*")
    i = 1 + where % max(body_end - 1, 1)
    line[i] ^= flip
    # One changed body byte always changes the XOR, or makes the body unframeable.
    with pytest.raises(FramingError):
        p.decode(bytes(line))


def test_checksum_is_the_nmea_xor():
    assert p.frame("PING,1") == b"$PING,1*%02X\n" % p.checksum(b"PING,1")
    assert p.checksum(b"GPGGA") == 0x47 ^ 0x50 ^ 0x47 ^ 0x47 ^ 0x41


def test_wrong_checksum_raises_checksum_error():
    with pytest.raises(ChecksumError, match="checksum"):
        p.decode(b"$PING,1*00\n")


def test_line_cut_before_its_checksum_raises_truncated_line_error():
    line = p.encode(p.Sample(1, 1, 1500, (500, 501)))
    with pytest.raises(TruncatedLineError):
        p.decode(line[: line.rindex(b"*")])
    with pytest.raises(TruncatedLineError):
        p.decode(line[: line.rindex(b"*") + 2])


def test_garbage_raises_framing_error():
    with pytest.raises(FramingError):
        p.decode(b"\xae\x93Vd\xde\x8c")


def test_unknown_type_raises_unknown_message_error():
    with pytest.raises(UnknownMessageError, match="FLY"):
        p.decode(p.frame("FLY,1"))


@pytest.mark.parametrize(
    "body",
    ["PWM,1", "PWM,1,3000", "PWM,0,1500", "S,1,1,1500,1,2,5", "VER,1,x,4,2,10,1023,Q",
     "STEP,0", f"STEP,{p.STEP_MAX_MS + 1}", "STEP"],
)  # fmt: skip
def test_known_type_with_bad_fields_raises_malformed_message_error(body):
    with pytest.raises(MalformedMessageError):
        p.decode(p.frame(body))


def test_overlong_run_without_terminator_costs_one_bad_line_then_resyncs():
    framer = p.LineFramer()
    out = framer.feed(b"x" * (p.MAX_LINE_BYTES + 10))
    out += framer.feed(b"yyy\n" + p.encode(p.Arm()))
    assert len(out) == 2
    with pytest.raises(FramingError):
        p.decode(out[0])
    assert p.decode(out[1]) == p.Arm()


def test_every_example_line_in_the_protocol_document_decodes():
    doc = (Path(__file__).resolve().parent.parent / "docs" / "bench_protocol.md").read_text()
    lines = [
        line.split(":", 1)[1].strip()
        for line in doc.splitlines()
        if line.startswith(("board: $", "host:  $"))
    ]
    assert len(lines) >= 10
    for line in lines:
        p.decode(line.encode())


@given(
    st.integers(1, 4),
    st.integers(1, 4),
    st.sets(st.sampled_from(p.OPTIONAL_FIELDS)).map(lambda s: "".join(sorted(s))),
    st.sampled_from([255, 1023, 4095]),
)
def test_the_longest_sample_line_is_what_the_widest_values_encode_to(
    motors, per_motor, fields, adc_max
):
    sensors = motors * per_motor
    widest = {c: 10 ** p.OPTIONAL_DIGITS[c] - 1 for c in fields}
    line = p.encode(
        p.Sample(
            t_ms=10**p.TIME_DIGITS - 1,
            motor=motors,
            pwm_us=10**p.PWM_DIGITS - 1,
            adc=(adc_max,) * sensors,
            rpm=widest.get("R"),
            voltage_mv=widest.get("V"),
            current_ma=widest.get("I"),
            torque_unm=widest.get("T"),
        )
    )
    assert p.sample_line_max_bytes(motors, sensors, fields, adc_max) == len(line)


def test_the_shortest_stream_period_carries_a_whole_line_at_the_baud_rate():
    # 72 bytes of 10 bits at 115200 baud take 6.25 ms: 7 whole milliseconds.
    assert p.sample_line_max_bytes(4, 8, "", 1023) == 72
    assert p.min_stream_period_ms(72, 115200) == 7
    assert p.min_stream_period_ms(115, 115200) == 10
    assert p.min_stream_period_ms(72, 1_000_000) == 1

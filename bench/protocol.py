"""The rig's serial line protocol: a pure codec, with framing kept apart from transport.

Every line is ``$BODY*HH\\n`` where ``BODY`` is printable ASCII without ``$`` or ``*``, fields
separated by commas, the first field the message type, and ``HH`` the XOR of the body's bytes
in two upper-case hex digits (the NMEA 0183 checksum). ``docs/bench_protocol.md`` is the
reference; the firmware sketch ``bench/firmware/thrust_rig.ino`` and the virtual rig
(:mod:`bench.board`) implement the board side.

This module has no I/O: :class:`LineFramer` cuts a byte stream into lines, :func:`encode`
turns a message into bytes and :func:`decode` turns one line into a message or raises a typed
:class:`~bench.errors.ProtocolError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bench.errors import (
    ChecksumError,
    FramingError,
    MalformedMessageError,
    TruncatedLineError,
    UnknownMessageError,
)

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 160
"""Longest line either side may send, terminator included (fits an Arduino's buffer)."""
START = ord("$")
STAR = ord("*")
TERMINATOR = b"\n"
PWM_FLOOR_US = 800
PWM_CEIL_US = 2200
OPTIONAL_FIELDS = "RVIT"
"""Letters of the optional sample fields a board declares in VER: rpm, voltage, current, torque."""
UART_BITS_PER_BYTE = 10
"""8N1: a start bit, 8 data bits, a stop bit."""
TIME_DIGITS = 10
"""A board's millisecond clock is 32 bits: up to 10 digits."""
PWM_DIGITS = 4
OPTIONAL_DIGITS = {"R": 6, "V": 5, "I": 6, "T": 8}
STEP_MAX_MS = 1000
"""Longest ``STEP`` a host may ask for (ms): more than the 500 ms watchdog, which a step
of a lock-step board runs in, so a host that steps too far sees the watchdog fire."""
"""Widest value of each optional sample field (rpm, mV, mA, uN*m)."""


def checksum(body: bytes) -> int:
    """XOR of the body's bytes (NMEA 0183 style)."""
    value = 0
    for byte in body:
        value ^= byte
    return value


def frame(body: str) -> bytes:
    """``$BODY*HH\\n`` for a body of printable ASCII without ``$``, ``*`` or a newline."""
    raw = body.encode("ascii")
    if any(b < 0x20 or b > 0x7E or b in (START, STAR) for b in raw):
        raise MalformedMessageError(f"body has characters a frame cannot carry: {body!r}")
    line = b"$" + raw + b"*" + f"{checksum(raw):02X}".encode() + TERMINATOR
    if len(line) > MAX_LINE_BYTES:
        raise MalformedMessageError(f"line of {len(line)} bytes exceeds {MAX_LINE_BYTES}")
    return line


def unframe(line: bytes) -> str:
    """The body of one line (terminator optional); raises a typed framing error."""
    line = line.rstrip(b"\r\n")
    if not line.startswith(b"$"):
        raise FramingError(f"not a frame (no leading '$'): {line[:40]!r}")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star - 1 < 2:
        raise TruncatedLineError(f"line ends before its checksum: {line[:40]!r}")
    if len(line) - star - 1 > 2:
        raise FramingError(f"bytes after the checksum: {line[:40]!r}")
    body, tail = line[1:star], line[star + 1 :]
    if any(b < 0x20 or b > 0x7E or b in (START, STAR) for b in body):
        raise FramingError(f"body has non-printable or reserved bytes: {line[:40]!r}")
    try:
        expected = int(tail.decode("ascii"), 16)
    except (UnicodeDecodeError, ValueError) as exc:
        raise FramingError(f"checksum is not hex: {tail!r}") from exc
    got = checksum(body)
    if got != expected:
        raise ChecksumError(f"checksum {expected:02X} given, body sums to {got:02X}: {line[:40]!r}")
    return body.decode("ascii")


def sample_line_max_bytes(motors: int, sensors: int, fields: str, adc_max: int) -> int:
    """Bytes of the longest ``S`` line a board with this VER sends, terminator included."""
    digits = (
        TIME_DIGITS
        + len(str(motors))
        + PWM_DIGITS
        + len("1")
        + len(str(sensors))
        + sensors * len(str(adc_max))
        + sum(OPTIONAL_DIGITS[c] for c in fields)
    )
    # One comma before each of t, motor, pwm, armed, n, every count and every optional field.
    commas = 5 + sensors + len(OPTIONAL_FIELDS)
    return len("$S") + commas + digits + len("*HH\n")


def min_stream_period_ms(line_bytes: int, baud: int) -> int:
    """Shortest whole-millisecond period at which lines of ``line_bytes`` fit the link."""
    return -(-line_bytes * UART_BITS_PER_BYTE * 1000 // baud)


class LineFramer:
    """Cuts a byte stream into lines; transport-agnostic (feed it whatever was read).

    An overlong run of bytes without a terminator is reported as a :class:`FramingError`
    line once and then discarded up to the next terminator, so one burst of noise costs
    one error and not the rest of the stream.
    """

    def __init__(self, max_line_bytes: int = MAX_LINE_BYTES) -> None:
        self._buf = bytearray()
        self._max = max_line_bytes
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes]:
        """Append received bytes; return the complete lines (terminator stripped)."""
        self._buf += data
        lines: list[bytes] = []
        while True:
            nl = self._buf.find(TERMINATOR)
            if nl < 0:
                if len(self._buf) > self._max and not self._discarding:
                    lines.append(bytes(self._buf[: self._max]))
                    self._discarding = True
                if self._discarding:
                    self._buf.clear()
                break
            chunk = bytes(self._buf[:nl])
            del self._buf[: nl + 1]
            if self._discarding:
                self._discarding = False
                continue
            chunk = chunk.rstrip(b"\r")
            if chunk:
                lines.append(chunk)
        return lines

    def reset(self) -> None:
        """Forget a partial line (after reopening a port)."""
        self._buf.clear()
        self._discarding = False


# --- messages ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hello:
    """Host -> board: start a session speaking ``version``."""

    version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class Arm:
    """Host -> board: allow PWM above the minimum; clears a watchdog latch."""


@dataclass(frozen=True)
class Disarm:
    """Host -> board: every motor to the minimum PWM, PWM commands refused until ARM."""


@dataclass(frozen=True)
class Pwm:
    """Host -> board: set one motor's pulse width (microseconds)."""

    motor: int
    pwm_us: int


@dataclass(frozen=True)
class Ping:
    """Host -> board: keepalive; feeds the watchdog, no reply."""

    seq: int = 0


@dataclass(frozen=True)
class Stream:
    """Host -> board: stream a sample every ``period_ms`` (0 stops the stream)."""

    period_ms: int


@dataclass(frozen=True)
class Load:
    """Host -> board: put ``grams`` on every force sensor (known-load mode); None ends it.

    Only a rig with an automatic load changer (the virtual rig) supports it; a manual rig
    answers ``ERR,UNSUPPORTED`` and the host asks the user to place the weights.
    """

    grams: float | None


@dataclass(frozen=True)
class Step:
    """Host -> board: advance a lock-step board's clock by ``ms`` (a virtual rig started
    with ``bench emulate --lockstep``; its clock stands still between steps). The board
    runs its physics, samples and watchdog through those ``ms`` and answers
    ``ACK,STEP,<board ms>`` after the step's last sample; a board that keeps its own time
    (every real one) answers ``ERR,UNSUPPORTED`` or ``ERR,UNKNOWN``."""

    ms: int


@dataclass(frozen=True)
class Ready:
    """Board -> host: sent after reset (and every second until HELLO)."""

    version: int
    firmware: str


@dataclass(frozen=True)
class Version:
    """Board -> host: answer to HELLO, describing the rig."""

    version: int
    firmware: str
    motors: int
    sensors_per_motor: int
    r_m_ohm: int
    adc_max: int
    fields: str = ""
    """Letters of :data:`OPTIONAL_FIELDS` the samples carry."""


@dataclass(frozen=True)
class Ack:
    """Board -> host: a command was done; ``detail`` repeats its arguments."""

    command: str
    detail: tuple[str, ...] = ()


@dataclass(frozen=True)
class Err:
    """Board -> host: a command was refused (``code`` e.g. NOT_ARMED, RANGE, VERSION)."""

    code: str
    detail: str = ""


@dataclass(frozen=True)
class WatchdogFired:
    """Board -> host: the watchdog disarmed the board at board time ``t_ms`` (latched)."""

    t_ms: int


@dataclass(frozen=True)
class Sample:
    """Board -> host: one reading. ``adc`` has one raw count per force sensor (all sensors,
    motor after motor); ``motor`` is the motor last commanded (0 if none) and ``pwm_us``
    its output. Optional fields are None when the rig does not measure them."""

    t_ms: int
    motor: int
    pwm_us: int
    adc: tuple[int, ...]
    rpm: int | None = None
    voltage_mv: int | None = None
    current_ma: int | None = None
    torque_unm: int | None = None
    """Yaw reaction torque in micro-newton-metres."""
    armed: bool = field(default=True)


Message = (
    Hello
    | Arm
    | Disarm
    | Pwm
    | Ping
    | Stream
    | Load
    | Step
    | Ready
    | Version
    | Ack
    | Err
    | WatchdogFired
    | Sample
)


def _opt(value: int | None) -> str:
    return "" if value is None else str(int(value))


def _fmt_grams(grams: float) -> str:
    return f"{grams:.3f}".rstrip("0").rstrip(".")


def body_of(msg: Message) -> str:
    """The frame body of a message (no ``$``, checksum or terminator)."""
    match msg:
        case Hello(version=v):
            return f"HELLO,{int(v)}"
        case Arm():
            return "ARM"
        case Disarm():
            return "DISARM"
        case Pwm(motor=m, pwm_us=p):
            return f"PWM,{int(m)},{int(p)}"
        case Ping(seq=s):
            return f"PING,{int(s)}"
        case Stream(period_ms=p):
            return f"STREAM,{int(p)}"
        case Load(grams=g):
            return "LOAD,OFF" if g is None else f"LOAD,{_fmt_grams(g)}"
        case Step(ms=ms):
            return f"STEP,{int(ms)}"
        case Ready(version=v, firmware=f):
            return f"READY,{int(v)},{f}"
        case Version():
            return (
                f"VER,{msg.version},{msg.firmware},{msg.motors},{msg.sensors_per_motor},"
                f"{msg.r_m_ohm},{msg.adc_max},{msg.fields or '-'}"
            )
        case Ack(command=c, detail=d):
            return ",".join(("ACK", c, *d))
        case Err(code=c, detail=d):
            return f"ERR,{c},{d}" if d else f"ERR,{c}"
        case WatchdogFired(t_ms=t):
            return f"WDT,{int(t)}"
        case Sample():
            fields = [
                "S",
                str(int(msg.t_ms)),
                str(int(msg.motor)),
                str(int(msg.pwm_us)),
                "1" if msg.armed else "0",
                str(len(msg.adc)),
                *(str(int(a)) for a in msg.adc),
                _opt(msg.rpm),
                _opt(msg.voltage_mv),
                _opt(msg.current_ma),
                _opt(msg.torque_unm),
            ]
            return ",".join(fields)
    raise MalformedMessageError(f"not a protocol message: {msg!r}")


def encode(msg: Message) -> bytes:
    """One framed line for a message."""
    return frame(body_of(msg))


def _int(text: str, what: str, lo: int | None = None, hi: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError as exc:
        raise MalformedMessageError(f"{what}: not an integer: {text!r}") from exc
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise MalformedMessageError(f"{what}: {value} outside {lo}..{hi}")
    return value


def _opt_int(text: str, what: str) -> int | None:
    return None if text == "" else _int(text, what)


def _count(fields: list[str], n: int, kind: str) -> None:
    if len(fields) != n:
        raise MalformedMessageError(f"{kind} takes {n - 1} fields, got {len(fields) - 1}")


def _ident(text: str, what: str) -> str:
    if not text or any(c in ", " for c in text):
        raise MalformedMessageError(f"{what}: bad identifier {text!r}")
    return text


def parse_body(body: str) -> Message:
    """The message of a frame body; raises Unknown/MalformedMessageError."""
    fields = body.split(",")
    kind = fields[0]
    if kind == "HELLO":
        _count(fields, 2, kind)
        return Hello(_int(fields[1], "HELLO version", 0))
    if kind == "ARM":
        _count(fields, 1, kind)
        return Arm()
    if kind == "DISARM":
        _count(fields, 1, kind)
        return Disarm()
    if kind == "PWM":
        _count(fields, 3, kind)
        return Pwm(
            _int(fields[1], "PWM motor", 1, 16),
            _int(fields[2], "PWM pulse width", PWM_FLOOR_US, PWM_CEIL_US),
        )
    if kind == "PING":
        _count(fields, 2, kind)
        return Ping(_int(fields[1], "PING seq", 0))
    if kind == "STREAM":
        _count(fields, 2, kind)
        return Stream(_int(fields[1], "STREAM period", 0, 60000))
    if kind == "LOAD":
        _count(fields, 2, kind)
        if fields[1] == "OFF":
            return Load(None)
        try:
            grams = float(fields[1])
        except ValueError as exc:
            raise MalformedMessageError(f"LOAD grams: not a number: {fields[1]!r}") from exc
        if not (0.0 <= grams <= 100000.0):
            raise MalformedMessageError(f"LOAD grams: {grams} outside 0..100000")
        return Load(grams)
    if kind == "STEP":
        _count(fields, 2, kind)
        return Step(_int(fields[1], "STEP ms", 1, STEP_MAX_MS))
    if kind == "READY":
        _count(fields, 3, kind)
        return Ready(_int(fields[1], "READY version", 0), _ident(fields[2], "READY firmware"))
    if kind == "VER":
        _count(fields, 8, kind)
        flags = "" if fields[7] == "-" else fields[7]
        if any(c not in OPTIONAL_FIELDS for c in flags):
            raise MalformedMessageError(f"VER fields: unknown letters in {flags!r}")
        return Version(
            _int(fields[1], "VER version", 0),
            _ident(fields[2], "VER firmware"),
            _int(fields[3], "VER motors", 1, 16),
            _int(fields[4], "VER sensors per motor", 1, 8),
            _int(fields[5], "VER measurement resistor", 1),
            _int(fields[6], "VER adc max", 1),
            flags,
        )
    if kind == "ACK":
        if len(fields) < 2:
            raise MalformedMessageError("ACK takes at least 1 field")
        return Ack(_ident(fields[1], "ACK command"), tuple(fields[2:]))
    if kind == "ERR":
        if len(fields) not in (2, 3):
            raise MalformedMessageError("ERR takes 1 or 2 fields")
        return Err(_ident(fields[1], "ERR code"), fields[2] if len(fields) == 3 else "")
    if kind == "WDT":
        _count(fields, 2, kind)
        return WatchdogFired(_int(fields[1], "WDT time", 0))
    if kind == "S":
        if len(fields) < 6:
            raise MalformedMessageError(f"S too short: {len(fields) - 1} fields")
        n = _int(fields[5], "S sensor count", 0, 64)
        _count(fields, 6 + n + 4, kind)
        adc = tuple(_int(a, "S adc", 0, 65535) for a in fields[6 : 6 + n])
        rest = fields[6 + n :]
        return Sample(
            t_ms=_int(fields[1], "S time", 0),
            motor=_int(fields[2], "S motor", 0, 16),
            pwm_us=_int(fields[3], "S pwm", 0, 65535),
            armed=_int(fields[4], "S armed", 0, 1) == 1,
            adc=adc,
            rpm=_opt_int(rest[0], "S rpm"),
            voltage_mv=_opt_int(rest[1], "S voltage"),
            current_ma=_opt_int(rest[2], "S current"),
            torque_unm=_opt_int(rest[3], "S torque"),
        )
    raise UnknownMessageError(f"unknown message type {kind!r}")


def decode(line: bytes) -> Message:
    """The message of one framed line; raises a typed :class:`~bench.errors.ProtocolError`."""
    return parse_body(unframe(line))

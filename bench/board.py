"""The board's side of the protocol as a pure state machine (what the firmware sketch does).

Time (seconds of board time) is an input of every call; the methods return the lines to
send and the events a shell may log. No I/O, no clock. The virtual rig (:mod:`bench.rig`)
drives it; ``bench/firmware/thrust_rig.ino`` implements the same behaviour in C++.

Rules (see docs/bench_protocol.md):

- until a valid HELLO the board announces ``READY`` every :data:`READY_REPEAT_S`;
- ``HELLO`` with another version gets ``ERR,VERSION``; with ours, ``VER`` and a new session
  (disarmed, stream off, known load off);
- ``STREAM`` below the shortest period the link carries is raised to it (the ACK says);
- ``ARM`` allows PWM above the minimum and clears a watchdog latch; ``DISARM`` puts every
  motor to the minimum; a PWM above the minimum while disarmed gets ``ERR,NOT_ARMED``;
- one motor at a time: a PWM above the minimum for a motor while another runs gets
  ``ERR,BUSY``;
- watchdog: armed and no valid host line for :data:`WATCHDOG_S` -> every motor to the
  minimum, disarmed, ``WDT`` sent; PWM refused until an explicit ``ARM`` (latched);
- a line with a bad checksum, truncated, unknown or malformed gets ``ERR,<kind>`` and does
  not feed the watchdog;
- ``STEP`` (lock-step boards only, :attr:`BoardConfig.lockstep`; others answer
  ``ERR,UNSUPPORTED``) feeds the watchdog and asks the shell to run the board's clock that
  far (:attr:`BoardCore.step_s`); the shell sends :meth:`BoardCore.step_done`'s ACK after
  the step's last sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bench import protocol as p
from bench.errors import (
    ChecksumError,
    FramingError,
    ProtocolError,
    TruncatedLineError,
    UnknownMessageError,
)

WATCHDOG_S = 0.5
READY_REPEAT_S = 1.0
VIRTUAL_READY_REPEAT_S = 0.2
"""The virtual rig announces faster so that a test opening its port waits little."""
FIRMWARE_NAME = "virtual-rig"
LOCKSTEP_FIRMWARE_NAME = "virtual-rig-lockstep"
"""What a lock-step virtual rig calls itself in VER, so that a host which does not step
it is told why no sample comes."""


@dataclass(frozen=True)
class BoardEvent:
    """Something a rig log should record: ``kind`` is arm, disarm, motor_stop, watchdog,
    session, bad_line or pwm; ``t_s`` board time in seconds."""

    kind: str
    t_s: float
    detail: dict = field(default_factory=dict)


@dataclass
class BoardConfig:
    """What the board is and what it measures."""

    motors: int = 4
    sensors_per_motor: int = 2
    r_m_ohm: int = 10000
    adc_max: int = 1023
    pwm_min_us: int = 1000
    pwm_max_us: int = 2000
    fields: str = "RVIT"
    firmware: str = FIRMWARE_NAME
    supports_load: bool = True
    ready_repeat_s: float = READY_REPEAT_S
    link_baud: int | None = None
    """The serial link's baud rate, which bounds the stream period as on the firmware;
    None for a pseudo-terminal, which carries any rate."""
    lockstep: bool = False
    """The board's clock is advanced by the host's ``STEP`` lines instead of running."""

    def min_stream_period_ms(self) -> int:
        """The shortest stream period the link carries (1 ms without a baud limit)."""
        if self.link_baud is None:
            return 1
        line = p.sample_line_max_bytes(
            self.motors, self.motors * self.sensors_per_motor, self.fields, self.adc_max
        )
        return p.min_stream_period_ms(line, self.link_baud)


class BoardCore:
    """The firmware's logic; feed it host lines and ticks, send what it returns."""

    def __init__(self, config: BoardConfig, now_s: float = 0.0) -> None:
        self.config = config
        self.in_session = False
        self.armed = False
        self.latched = False
        self.pwm_us = [config.pwm_min_us] * config.motors
        self.active_motor = 0
        self.stream_period_s = 0.0
        self.load_g: float | None = None
        self.last_valid_s = now_s
        self._next_ready_s = now_s
        self._next_sample_s = now_s
        self.step_s = 0.0
        """Board seconds a ``STEP`` asked for that the shell has not run yet."""

    # -- helpers ------------------------------------------------------------------------
    def _running(self) -> list[int]:
        return [i + 1 for i, v in enumerate(self.pwm_us) if v > self.config.pwm_min_us]

    def _stop_all(self, now_s: float, cause: str) -> list[BoardEvent]:
        events = [
            BoardEvent("motor_stop", now_s, {"motor": m, "cause": cause}) for m in self._running()
        ]
        self.pwm_us = [self.config.pwm_min_us] * self.config.motors
        if self.armed:
            events.append(BoardEvent("disarm", now_s, {"cause": cause}))
        self.armed = False
        return events

    def _err(self, code: str, detail: str = "") -> bytes:
        clean = "".join(c if " " <= c <= "~" and c not in "$*" else "?" for c in detail)
        return p.encode(p.Err(code, clean.replace(",", ";")[:60]))

    # -- inputs -------------------------------------------------------------------------
    def on_line(self, raw: bytes, now_s: float) -> tuple[list[bytes], list[BoardEvent]]:
        """Handle one host line (terminator stripped) received at board time ``now_s``."""
        try:
            msg = p.decode(raw)
        except ProtocolError as exc:
            code = (
                "CHECKSUM"
                if isinstance(exc, ChecksumError)
                else "TRUNCATED"
                if isinstance(exc, TruncatedLineError)
                else "FRAMING"
                if isinstance(exc, FramingError)
                else "UNKNOWN"
                if isinstance(exc, UnknownMessageError)
                else "MALFORMED"
            )
            return [self._err(code, str(exc))], [BoardEvent("bad_line", now_s, {"code": code})]
        host_messages = p.Hello | p.Arm | p.Disarm | p.Pwm | p.Ping | p.Stream | p.Load | p.Step
        if not isinstance(msg, host_messages):
            return [self._err("UNKNOWN", f"not a host message: {type(msg).__name__}")], []
        if isinstance(msg, p.Hello):
            return self._hello(msg, now_s)
        if not self.in_session:
            return [self._err("NO_SESSION", "send HELLO first")], []
        self.last_valid_s = now_s
        return self._command(msg, now_s)

    def _hello(self, msg: p.Hello, now_s: float) -> tuple[list[bytes], list[BoardEvent]]:
        if msg.version != p.PROTOCOL_VERSION:
            return [self._err("VERSION", f"board speaks {p.PROTOCOL_VERSION}")], []
        events = self._stop_all(now_s, "new_session")
        self.in_session = True
        self.latched = False
        self.stream_period_s = 0.0
        self.load_g = None
        self.active_motor = 0
        self.last_valid_s = now_s
        c = self.config
        ver = p.Version(
            p.PROTOCOL_VERSION,
            c.firmware,
            c.motors,
            c.sensors_per_motor,
            c.r_m_ohm,
            c.adc_max,
            c.fields,
        )
        return [p.encode(ver)], [*events, BoardEvent("session", now_s)]

    def _command(self, msg: p.Message, now_s: float) -> tuple[list[bytes], list[BoardEvent]]:
        c = self.config
        match msg:
            case p.Ping():
                return [], []
            case p.Arm():
                was = self.armed
                self.armed, self.latched = True, False
                events = [] if was else [BoardEvent("arm", now_s)]
                return [p.encode(p.Ack("ARM"))], events
            case p.Disarm():
                events = self._stop_all(now_s, "disarm")
                return [p.encode(p.Ack("DISARM"))], events
            case p.Stream(period_ms=asked):
                # As the firmware: a period the link cannot carry is raised to one it can,
                # and the ACK says which.
                ms = max(asked, c.min_stream_period_ms()) if asked else 0
                self.stream_period_s = ms / 1000.0
                self._next_sample_s = now_s
                return [p.encode(p.Ack("STREAM", (str(ms),)))], []
            case p.Load(grams=g):
                if not c.supports_load:
                    return [self._err("UNSUPPORTED", "place the weights by hand")], []
                if g is not None and self._running():
                    return [self._err("BUSY", "stop the motor before loading")], []
                self.load_g = g
                detail = ("OFF",) if g is None else (p._fmt_grams(g),)
                return [p.encode(p.Ack("LOAD", detail))], [BoardEvent("load", now_s, {"g": g})]
            case p.Pwm(motor=m, pwm_us=us):
                return self._pwm(m, us, now_s)
            case p.Step(ms=ms):
                if not c.lockstep:
                    return [self._err("UNSUPPORTED", "this board keeps its own time")], []
                self.step_s += ms / 1000.0
                return [], []
        return [self._err("UNKNOWN", type(msg).__name__)], []

    def _pwm(self, motor: int, us: int, now_s: float) -> tuple[list[bytes], list[BoardEvent]]:
        c = self.config
        if not 1 <= motor <= c.motors:
            return [self._err("RANGE", f"motor {motor} not 1..{c.motors}")], []
        if not c.pwm_min_us <= us <= c.pwm_max_us:
            return [self._err("RANGE", f"pwm {us} not {c.pwm_min_us}..{c.pwm_max_us}")], []
        events: list[BoardEvent] = []
        if us > c.pwm_min_us:
            if not self.armed:
                code = "LATCHED" if self.latched else "NOT_ARMED"
                return [self._err(code, "send ARM first")], []
            others = [m for m in self._running() if m != motor]
            if others:
                return [self._err("BUSY", f"motor {others[0]} is running")], []
            if self.load_g is not None:
                return [self._err("BUSY", "known load on the sensors")], []
        elif self.pwm_us[motor - 1] > c.pwm_min_us:
            events.append(BoardEvent("motor_stop", now_s, {"motor": motor, "cause": "pwm_min"}))
        self.pwm_us[motor - 1] = us
        self.active_motor = motor
        return [p.encode(p.Ack("PWM", (str(motor), str(us))))], events

    def step_done(self, now_s: float) -> bytes:
        """The ACK of the ``STEP`` the shell has run, at board time ``now_s``."""
        self.step_s = 0.0
        return p.encode(p.Ack("STEP", (str(round(now_s * 1000)),)))

    def tick(self, now_s: float) -> tuple[list[bytes], list[BoardEvent]]:
        """Periodic work at board time ``now_s``: READY announcements and the watchdog."""
        out: list[bytes] = []
        events: list[BoardEvent] = []
        if not self.in_session and now_s >= self._next_ready_s:
            out.append(p.encode(p.Ready(p.PROTOCOL_VERSION, self.config.firmware)))
            self._next_ready_s = now_s + self.config.ready_repeat_s
        if self.armed and now_s - self.last_valid_s >= WATCHDOG_S:
            events += self._stop_all(now_s, "watchdog")
            self.latched = True
            events.append(BoardEvent("watchdog", now_s, {"last_valid_s": self.last_valid_s}))
            out.append(p.encode(p.WatchdogFired(int(now_s * 1000))))
        return out, events

    def link_lost(self, now_s: float) -> list[BoardEvent]:
        """The host closed the port (a native-USB board sees DTR drop): stop at once."""
        events = self._stop_all(now_s, "link_lost")
        self.in_session = False
        self.stream_period_s = 0.0
        return events

    def next_deadline_s(self) -> float:
        """The next board time at which :meth:`tick` or a sample is due."""
        times = []
        if not self.in_session:
            times.append(self._next_ready_s)
        if self.armed:
            times.append(self.last_valid_s + WATCHDOG_S)
        if self.stream_period_s > 0:
            times.append(self._next_sample_s)
        return min(times) if times else float("inf")

    def sample_due(self, now_s: float) -> bool:
        """True when a sample should be sent now (and schedules the next one)."""
        if self.stream_period_s <= 0 or now_s < self._next_sample_s:
            return False
        self._next_sample_s += self.stream_period_s
        if self._next_sample_s < now_s:
            self._next_sample_s = now_s + self.stream_period_s
        return True

    def sample_line(self, now_s: float, adc: tuple[int, ...], extra: dict) -> bytes:
        """The ``S`` line for a reading; ``extra`` holds rpm/voltage_mv/current_ma/torque_unm."""
        m = self.active_motor
        f = self.config.fields
        sample = p.Sample(
            t_ms=int(now_s * 1000),
            motor=m,
            pwm_us=self.pwm_us[m - 1] if m else self.config.pwm_min_us,
            adc=adc,
            rpm=extra.get("rpm") if "R" in f else None,
            voltage_mv=extra.get("voltage_mv") if "V" in f else None,
            current_ma=extra.get("current_ma") if "I" in f else None,
            torque_unm=extra.get("torque_unm") if "T" in f else None,
            armed=self.armed,
        )
        return p.encode(sample)

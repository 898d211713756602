"""The host side of the rig: a pyserial client that keeps the motor safe on every way out.

Safety rules it enforces:

- it says HELLO at once and again every :data:`HELLO_RETRY_S` (and on a READY) until the
  board answers, for up to :data:`READY_TIMEOUT_S` (opening the port resets an Arduino
  through DTR and its bootloader takes a while), and checks the protocol version before
  anything else;
- it asks for the shortest stream period the link carries and uses the one the board says
  it holds;
- a keepalive thread pings every :data:`KEEPALIVE_S` so the board's 500 ms watchdog stays
  fed, but only while the main thread shows progress: a hung host lets the watchdog fire;
- PWM commands are clamped by a slew limit (ramps) and refused above the PWM limit;
  thrust and current are checked on every sample;
- measurement windows (:meth:`BenchClient.collect`), ramps and the stuck-sensor window are
  timed by the board's own sample timestamps (``window_clock="board"``, the default), so a
  busy host or a board slower than real time (a simulated one) changes neither the samples
  a window holds nor the slew; ``"host"`` times them by the host's clock instead. The
  timeouts for a silent board (late samples, replies, the handshake) are host time;
- ``window_clock="step"`` drives a lock-step virtual rig (``bench emulate --lockstep``):
  its clock stands still until the host's ``STEP`` lines run it, a window's length at a
  time, so the same rig gives the same samples however busy the machine; a sample is then
  late only when a ``STEP`` goes unanswered (the reply timeout);
- any fault (a bad line, a lost port, late samples, a stuck sensor, a limit, the board's
  watchdog) trips the client from whichever thread saw it: PWM minimum and DISARM are sent
  at once, and the main thread gets the typed error at its next call;
- :meth:`BenchClient.close` (and leaving the ``with`` block, by a normal end, an exception,
  Ctrl-C or SIGTERM via :func:`bench.arming.terminate_on_sigterm`) stops the motor the same
  way.

The per-sample checks are :mod:`bench.limits`, the sample buffer and its windows
:mod:`bench.windows`, the handshake's verdict on VER :mod:`bench.board_info`.
"""

from __future__ import annotations

import collections
import contextlib
import sys
import threading
import time
from collections.abc import Callable

import serial

from bench import protocol as p
from bench.board import LOCKSTEP_FIRMWARE_NAME
from bench.board_info import BoardInfo, board_info_from_reply
from bench.errors import (
    BenchError,
    BoardError,
    HandshakeError,
    LimitError,
    LinkError,
    PortLostError,
    ProtocolError,
    SamplesLateError,
    WatchdogTrippedError,
)
from bench.limits import Limits, SampleMonitor
from bench.pacing import PacedLoop
from bench.windows import MS_PER_S, SampleWindows, TimedSample

BAUD = 115200
READ_TIMEOUT_S = 0.01
READY_TIMEOUT_S = 3.0
"""How long the handshake may take: an Arduino's bootloader takes about 1.6 s after the
DTR reset."""
HELLO_RETRY_S = 0.25
"""HELLO is repeated this often until the board answers (a resetting board drops it)."""
REPLY_TIMEOUT_S = 1.0
KEEPALIVE_S = 0.1
HEARTBEAT_STALE_S = 1.0
"""If the main thread has not shown progress for this long the keepalive stops."""
SAMPLE_TIMEOUT_S = 0.25
STUCK_WINDOW_S = 0.2
RAMP_PERIOD_S = 0.02
WINDOW_CLOCKS = ("board", "host", "step")
"""What times the measurement windows and ramps: the samples' board timestamps, the
host's clock, or the host itself stepping a lock-step board's clock (``STEP``)."""
STEP_CHUNK_MS = 100
"""A window is stepped in chunks this long, so that the board's 500 ms watchdog, which
runs in its stepped time, sees a host line often enough."""


class BenchClient:
    """A session with the rig board over a pyserial port (see the module docstring)."""

    def __init__(
        self,
        link: serial.SerialBase,
        limits: Limits | None = None,
        *,
        keepalive_s: float = KEEPALIVE_S,
        sample_timeout_s: float = SAMPLE_TIMEOUT_S,
        stuck_window_s: float = STUCK_WINDOW_S,
        reply_timeout_s: float = REPLY_TIMEOUT_S,
        log: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        window_clock: str = "board",
    ) -> None:
        if window_clock not in WINDOW_CLOCKS:
            raise BenchError(
                f"window clock {window_clock!r}: choose from {', '.join(WINDOW_CLOCKS)}"
            )
        self.link = link
        self.window_clock = window_clock
        self.limits = limits or Limits()
        self.keepalive_s = keepalive_s
        self.reply_timeout_s = reply_timeout_s
        self.sample_timeout_s = sample_timeout_s
        self._log = log or (lambda text: print(f"bench: {text}", file=sys.stderr, flush=True))
        self._clock = clock
        self._write_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._windows = SampleWindows(clock, self.beat, self.check)
        self._checks = SampleMonitor(self.limits, stuck_window_s)
        self._replies: collections.deque[p.Message] = collections.deque(maxlen=1000)
        self._reply_cv = threading.Condition()
        self._framer = p.LineFramer()
        self._fault: BenchError | None = None
        self._closing = threading.Event()
        self._heartbeat_s = clock()
        self._streaming = False
        self._last_sample_s = clock()
        self.info: BoardInfo | None = None
        self.armed = False
        self.active_motor = 0
        self.commanded_us = self.limits.pwm_min_us
        self.stream_period_ms = 0
        """The sample period the board holds (its ACK to STREAM), 0 when not streaming."""
        self.thrust_of: Callable[[p.Sample], float] | None = None
        """Set by the sweep: thrust (N) of a sample, for the thrust limit."""
        self.stopped_reason: str | None = None
        self._reader = threading.Thread(target=self._read_loop, name="bench-reader", daemon=True)
        self._keeper = threading.Thread(target=self._keep_loop, name="bench-keepalive", daemon=True)
        self._reader.start()

    # -- opening ----------------------------------------------------------------------
    @classmethod
    def open(
        cls,
        port: str,
        limits: Limits | None = None,
        baud: int = BAUD,
        ready_timeout_s: float = READY_TIMEOUT_S,
        **kwargs: object,
    ) -> BenchClient:
        """Open ``port`` (a device path or any pyserial URL), wait for READY, handshake."""
        try:
            link = serial.serial_for_url(port, baudrate=baud, timeout=READ_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {port}: {exc}") from exc
        with contextlib.suppress(serial.SerialException, OSError):
            link.reset_input_buffer()
        client = cls(link, limits, **kwargs)  # type: ignore[arg-type]
        try:
            client._handshake(port, ready_timeout_s)
        except BaseException:
            client.close()
            raise
        return client

    def _handshake(self, port: str, ready_timeout_s: float) -> None:
        # A leading newline ends whatever partial line the board holds; a board that is
        # up answers HELLO at once, one that resets sends READY and then hears the next.
        deadline = self._clock() + ready_timeout_s
        ver: p.Message | None = None
        while ver is None:
            self._write_raw(p.TERMINATOR + p.encode(p.Hello(p.PROTOCOL_VERSION)))
            left = deadline - self._clock()
            if left <= 0:
                break
            reply = self._wait_reply(
                lambda m: isinstance(m, p.Version | p.Err | p.Ready), min(HELLO_RETRY_S, left)
            )
            if not isinstance(reply, p.Ready):
                ver = reply
        if ver is None:
            raise HandshakeError(
                f"no answer from {port} within {ready_timeout_s:.1f} s: is it the rig,"
                f" at {self.link.baudrate} baud?"
            )
        self.info = board_info_from_reply(ver)
        stepped = self.info.firmware == LOCKSTEP_FIRMWARE_NAME
        if stepped != (self.window_clock == "step"):
            raise HandshakeError(
                f"{port} is a lock-step rig: pass --window-clock step"
                if stepped
                else f"{port} keeps its own time ({self.info.firmware}): --window-clock step"
                " needs a lock-step virtual rig (bench emulate --lockstep)"
            )
        self._keeper.start()

    # -- plumbing -----------------------------------------------------------------------
    def beat(self) -> None:
        """Show the keepalive thread that the main thread is alive."""
        self._heartbeat_s = self._clock()

    def check(self) -> None:
        """Raise the fault that tripped the client, if any."""
        if self._fault is not None:
            raise self._fault

    @property
    def fault(self) -> BenchError | None:
        """The error that tripped the client, or None."""
        return self._fault

    def send(self, msg: p.Message) -> None:
        """Write one framed line; a failing port trips :class:`PortLostError`."""
        self._write_raw(p.encode(msg))

    def _write_raw(self, data: bytes) -> None:
        try:
            with self._write_lock:
                self.link.write(data)
        except (serial.SerialException, OSError) as exc:
            self.trip(PortLostError(f"serial port lost while writing: {exc}"))
            raise self._fault from exc  # type: ignore[misc]

    def _wait_reply(self, match: Callable[[p.Message], bool], timeout_s: float) -> p.Message | None:
        deadline = self._clock() + timeout_s
        with self._reply_cv:
            while True:
                while self._replies:
                    msg = self._replies.popleft()
                    if match(msg):
                        return msg
                self.check()
                left = deadline - self._clock()
                if left <= 0:
                    return None
                self._reply_cv.wait(min(left, 0.05))

    def request(self, msg: p.Message, expect: str, timeout_s: float | None = None) -> p.Ack:
        """Send a command and wait for its ACK (by default :attr:`reply_timeout_s`); ``ERR``
        raises :class:`BoardError`."""
        timeout_s = self.reply_timeout_s if timeout_s is None else timeout_s
        self.beat()
        self.check()
        with self._reply_cv:
            self._replies.clear()
        self.send(msg)
        reply = self._wait_reply(
            lambda m: isinstance(m, p.Err) or (isinstance(m, p.Ack) and m.command == expect),
            timeout_s,
        )
        if reply is None:
            err = LinkError(f"no ACK to {p.body_of(msg)} within {timeout_s:.1f} s")
            self.trip(err)
            raise err
        if isinstance(reply, p.Err):
            raise BoardError(reply.code, reply.detail)
        assert isinstance(reply, p.Ack)
        return reply

    def trip(self, err: BenchError) -> None:
        """Record the first fault, stop the motor at once, tell the user."""
        with self._state_lock:
            if self._fault is not None:
                return
            self._fault = err
        self._log(f"{err}; stopping the motor")
        self.stop_motor(f"fault: {type(err).__name__}")
        with self._reply_cv:
            self._reply_cv.notify_all()
        self._windows.wake()

    def stop_motor(self, reason: str = "stop") -> bool:
        """PWM minimum and DISARM, without waiting for replies (safe from any thread).

        Returns True when both lines were written; False if the port is gone (the board's
        link-loss stop or watchdog then stops the motor)."""
        ok = True
        lines = []
        if self.active_motor:
            lines.append(p.encode(p.Pwm(self.active_motor, self.limits.pwm_min_us)))
        lines.append(p.encode(p.Disarm()))
        try:
            with self._write_lock:
                self.link.write(b"".join(lines))
                self.link.flush()
        except (serial.SerialException, OSError, TypeError, AttributeError):
            ok = False
            self._log("port gone: the board's own stop (link loss / 500 ms watchdog) applies")
        self.armed = False
        self.commanded_us = self.limits.pwm_min_us
        self.stopped_reason = reason
        return ok

    # -- threads ------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._closing.is_set():
            try:
                waiting = self.link.in_waiting
                data = self.link.read(max(1, min(waiting, 4096)))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._closing.is_set():
                    self.trip(PortLostError(f"serial port lost: {exc}"))
                return
            now = self._clock()
            for line in self._framer.feed(data):
                try:
                    msg = p.decode(line)
                except ProtocolError as exc:
                    # Before VER, a torn line is the port's opening (the tail of a line the
                    # board was sending, boot noise): the handshake's HELLO starts afresh.
                    if self.info is not None:
                        self.trip(type(exc)(f"bad line from the board: {exc}"))
                    continue
                self._dispatch(msg, now)
            late = now - self._last_sample_s
            if (
                self._streaming
                and self.window_clock != "step"
                and self._fault is None
                and late > self.sample_timeout_s
            ):
                self.trip(
                    SamplesLateError(
                        f"no sample from the board for {late:.2f} s"
                        f" (timeout {self.sample_timeout_s:.2f} s)"
                    )
                )

    def _dispatch(self, msg: p.Message, now: float) -> None:
        if isinstance(msg, p.Sample):
            self._last_sample_s = now
            err = self._checks.check(
                msg, msg.t_ms / MS_PER_S if self._board_timed() else now, self.info, self.thrust_of
            )
            if err is not None:
                self.trip(err)
            self._windows.push(TimedSample(now, msg))
            return
        if isinstance(msg, p.WatchdogFired):
            self.trip(
                WatchdogTrippedError(
                    "the board's watchdog stopped the motor (no host line for 500 ms);"
                    " re-arm needed"
                )
            )
            return
        if isinstance(msg, p.Ready) and self.info is not None:
            self.trip(LinkError("the board reset itself (READY in mid-session)"))
            return
        with self._reply_cv:
            self._replies.append(msg)
            self._reply_cv.notify_all()

    def _board_timed(self) -> bool:
        """True when windows and ramps go by the board's time (which needs a stream)."""
        return self.window_clock in ("board", "step") and self._streaming

    def _keep_loop(self) -> None:
        sched = PacedLoop(self.keepalive_s, self._clock)
        seq = 0
        while not self._closing.is_set() and self._fault is None:
            sched.wait()
            if self._clock() - self._heartbeat_s > HEARTBEAT_STALE_S:
                continue
            seq += 1
            try:
                with self._write_lock:
                    self.link.write(p.encode(p.Ping(seq % 100000)))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._closing.is_set():
                    self.trip(PortLostError(f"serial port lost: {exc}"))
                return

    # -- commands -----------------------------------------------------------------------
    def link_period_ms(self) -> int:
        """The shortest sample period this link's baud rate carries for the board's samples."""
        if self.info is None:
            raise BenchError("the client has not completed its handshake")
        line = p.sample_line_max_bytes(
            self.info.motors, self.info.sensor_count, self.info.fields, self.info.adc_max
        )
        return p.min_stream_period_ms(line, self.link.baudrate)

    def stream(self, period_ms: int | None = None) -> int:
        """Start (or with 0 stop) the sample stream, by default at the shortest period the
        link carries; returns the period the board holds (its ACK), which may be longer."""
        asked = self.link_period_ms() if period_ms is None else period_ms
        ack = self.request(p.Stream(asked), "STREAM")
        try:
            held = int(ack.detail[0])
        except (IndexError, ValueError) as exc:
            raise ProtocolError(f"ACK,STREAM without a period: {ack}") from exc
        if held != asked:
            self._log(f"asked for a sample every {asked} ms; the board holds {held} ms")
        self.stream_period_ms = held
        self._last_sample_s = self._clock()
        self._windows.restart()  # a window opens at the new stream's first sample
        self._streaming = held > 0
        return held

    def arm(self) -> None:
        """ARM the board (after :func:`confirm_arming`)."""
        self.request(p.Arm(), "ARM")
        self.armed = True

    def disarm(self) -> None:
        """PWM minimum and DISARM, waiting for the ACK."""
        if self.active_motor:
            self.set_pwm(self.active_motor, self.limits.pwm_min_us)
        self.request(p.Disarm(), "DISARM")
        self.armed = False

    def load(self, grams: float | None) -> bool:
        """Ask the rig to put ``grams`` on every sensor (None lifts it); False if the rig
        cannot (a manual rig: the user places the weights)."""
        try:
            self.request(p.Load(grams), "LOAD")
        except BoardError as exc:
            if exc.code == "UNSUPPORTED":
                return False
            raise
        return True

    def set_pwm(self, motor: int, pwm_us: int) -> None:
        """One PWM command (no ramp); refused above the PWM limit, which trips the client."""
        lim = self.limits
        if not lim.pwm_min_us <= pwm_us <= lim.pwm_max_us:
            err = LimitError(
                f"PWM {pwm_us} us outside the limit {lim.pwm_min_us}..{lim.pwm_max_us}"
            )
            self.trip(err)
            raise err
        if self.info is not None and not 1 <= motor <= self.info.motors:
            raise BenchError(f"motor {motor} not on this rig (1..{self.info.motors})")
        self.active_motor = motor
        try:
            self.request(p.Pwm(motor, int(pwm_us)), "PWM")
        except BoardError as exc:
            self.trip(exc)
            raise
        self.commanded_us = int(pwm_us)

    def ramp_to(
        self, motor: int, pwm_us: int, on_sample: Callable[[TimedSample], None] | None = None
    ) -> None:
        """Move ``motor`` to ``pwm_us`` no faster than the slew limit."""
        if pwm_us > self.limits.pwm_max_us:
            err = LimitError(f"PWM {pwm_us} us above the limit {self.limits.pwm_max_us}")
            self.trip(err)
            raise err
        if motor != self.active_motor:
            self.commanded_us = self.limits.pwm_min_us
        step = max(1, int(self.limits.slew_us_s * RAMP_PERIOD_S))
        sched = PacedLoop(RAMP_PERIOD_S, self._clock)
        current = self.commanded_us
        while True:
            delta = pwm_us - current
            current += max(-step, min(step, delta))
            self.set_pwm(motor, current)
            if current == pwm_us:
                self._drain(on_sample)
                return
            if self._board_timed():
                self.collect(RAMP_PERIOD_S, on_sample)
            else:
                self._drain(on_sample)
                sched.wait()
            self.beat()

    def _drain(self, on_sample: Callable[[TimedSample], None] | None) -> None:
        batch = self._windows.drain()
        if on_sample is not None:
            for ts in batch:
                on_sample(ts)

    def discard_samples(self) -> None:
        """Forget buffered samples."""
        self._drain(None)

    def collect(
        self, duration_s: float, on_sample: Callable[[TimedSample], None] | None = None
    ) -> list[TimedSample]:
        """The samples not yet handed out and those of the next ``duration_s`` seconds
        (faults raise). Board-timed (see :attr:`window_clock`), the window opens at the
        board's time now, at most: the newest sample's stamp plus the host time since it
        came (a board runs at real time or slower, so samples still in the port's buffer
        when a user has placed a weight fall before it), and it closes at the first sample
        stamped at or after its end, which stays buffered for the next window: consecutive
        windows share no sample and lose none, however late the host reads them."""
        if self.window_clock == "step" and self._streaming:
            return self._step(duration_s, on_sample)
        if self._board_timed():
            return self._windows.collect_board(duration_s, on_sample)
        return self._windows.collect_host(duration_s, on_sample)

    def _step(
        self, duration_s: float, on_sample: Callable[[TimedSample], None] | None
    ) -> list[TimedSample]:
        """Run a lock-step board's clock ``duration_s`` on (whole ms, in chunks); every
        sample of the window has arrived when the last ``ACK,STEP`` does."""
        left_ms = max(1, round(duration_s * MS_PER_S))
        while left_ms > 0:
            chunk_ms = min(left_ms, STEP_CHUNK_MS)
            self.request(p.Step(chunk_ms), "STEP")
            left_ms -= chunk_ms
        out: list[TimedSample] = []
        for ts in self._windows.drain():
            if on_sample is not None:
                on_sample(ts)
            out.append(ts)
        return out

    # -- closing ------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the motor (PWM minimum + DISARM), stop streaming, close the port."""
        if self._closing.is_set():
            return
        if self.armed or self.active_motor:
            self.stop_motor("close")
        with (
            contextlib.suppress(serial.SerialException, OSError, TypeError, AttributeError),
            self._write_lock,
        ):
            self.link.write(p.encode(p.Stream(0)))
            self.link.flush()
        self._closing.set()
        for t in (self._reader, self._keeper):
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=1.0)
        with contextlib.suppress(serial.SerialException, OSError):
            self.link.close()

    def __enter__(self) -> BenchClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

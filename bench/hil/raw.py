"""A host without the client's logic, for checking the board side: raw lines out, the board's
replies in (used by the tests and the benchmark of the firmware in the loop)."""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass

import serial

from bench import protocol as p
from bench.client import BAUD
from bench.errors import ProtocolError
from bench.hil.rig import FirmwareRig
from bench.rig import RigError

REPLY_WAIT_S = 120.0
"""Wall-clock patience for a reply: generous, the simulator may run at a tenth of real time."""
READ_TIMEOUT_S = 0.05
WATCHDOG_PWM_US = 1500


class RawLink:
    """A pyserial port that sends raw lines and returns the board's replies."""

    def __init__(self, port: str, wait_s: float = REPLY_WAIT_S) -> None:
        self.link = serial.Serial(port, BAUD, timeout=READ_TIMEOUT_S)
        self.framer = p.LineFramer()
        self.wait_s = wait_s
        self._synced = False
        self._pending: collections.deque[p.Message] = collections.deque()

    def _messages(self) -> collections.deque[p.Message]:
        """Received messages not yet handed out (read what has arrived first)."""
        out = self._pending
        for line in self.framer.feed(self.link.read(4096)):
            try:
                out.append(p.decode(line))
            except ProtocolError:
                # The port may open in the middle of a line: until one good line, a torn one
                # is the opening, after it a fault.
                if self._synced:
                    raise
                continue
            self._synced = True
        return out

    def send(self, raw: bytes) -> None:
        """Write bytes as they are (a framed line, or not)."""
        self.link.write(raw)

    def next(self, skip: tuple[type, ...] = (p.Sample, p.Ready)) -> p.Message:
        """The board's next line that is none of ``skip``."""
        deadline = time.monotonic() + self.wait_s
        while time.monotonic() < deadline:
            messages = self._messages()
            while messages:
                msg = messages.popleft()
                if not isinstance(msg, skip):
                    return msg
        raise RigError(f"no reply from the board within {self.wait_s:.0f} s")

    def reply(self, raw: bytes, skip: tuple[type, ...] = (p.Sample, p.Ready)) -> p.Message:
        """Send ``raw``; the board's next line that is none of ``skip``."""
        self.send(raw)
        return self.next(skip)

    def hello(self) -> p.Version:
        """A newline and HELLO; the board's VER, past what an earlier session left in flight
        (its last samples and replies)."""
        self.send(p.TERMINATOR + p.frame("HELLO,1"))
        while not isinstance(msg := self.next(), p.Version | p.Err):
            continue
        if not isinstance(msg, p.Version):
            raise RigError(f"the board refused HELLO: {msg}")
        return msg

    def drain(self) -> list[p.Message]:
        """Every line already received, samples and READY left out."""
        messages = self._messages()
        out = [msg for msg in messages if not isinstance(msg, p.Sample | p.Ready)]
        messages.clear()
        return out

    def close(self) -> None:
        """Close the port."""
        self.link.close()

    def __enter__(self) -> RawLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class WatchdogTrial:
    """One watchdog check: board seconds from the host's last line to the end of the first
    motor-off pulse, and what the board answered to a PWM afterwards and to a new ARM."""

    latency_s: float
    after: p.Message
    rearm: p.Message


def watchdog_trial(rig: FirmwareRig, link: RawLink, motor: int = 1) -> WatchdogTrial:
    """Start a session, run ``motor``, go quiet until the board's watchdog stops it."""
    link.hello()
    link.reply(p.frame("ARM"))
    started = rig.board_s
    link.reply(p.frame(f"PWM,{motor},{WATCHDOG_PWM_US}"))

    def running(event: dict) -> bool:
        return event["motor"] == motor and event["pwm_us"] > WATCHDOG_PWM_US - 50

    pulse = rig.wait_event("pulse", running, after_s=started)
    wdt = link.next()
    if not isinstance(wdt, p.WatchdogFired):
        raise RigError(f"expected WDT from the board, got {wdt}")
    stop = rig.wait_event("motor_stop", lambda e: e["motor"] == motor, after_s=pulse["t_s"])
    quiet = [e for e in rig.events_of("host_line") if e["t_s"] <= stop["t_s"]][-1]
    after = link.reply(p.frame(f"PWM,{motor},{WATCHDOG_PWM_US}"))
    rearm = link.reply(p.frame("ARM"))
    link.reply(p.frame("DISARM"))
    return WatchdogTrial(stop["t_s"] - quiet["t_s"], after, rearm)

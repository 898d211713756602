"""The virtual rig's shell: serves :class:`~bench.board.BoardCore` over a real pseudo-terminal.

It owns the clock, the pty and the fault injection; the physics is :mod:`bench.rig_model`
and the protocol logic :mod:`bench.board`, both pure. Every board event (arm, disarm,
motor stop with its cause, watchdog, injected fault) is recorded with its board time, in
memory and optionally as JSON lines in a file, so a test can measure how long after a fault
the motor stopped.

Faults (:data:`FAULT_KINDS`):

- ``unplug``: the pty is closed (the host sees its port vanish); the board sees the link go
  and stops at once, as a native-USB board does when DTR drops;
- ``garbage``: a line of random bytes is sent;
- ``truncated``: the next sample is cut before its checksum;
- ``stuck``: the first sensor of the running motor freezes at its last count;
- ``late``: samples stop for :attr:`RigOptions.late_s` seconds.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench import rig_model
from bench.board import (
    FIRMWARE_NAME,
    LOCKSTEP_FIRMWARE_NAME,
    VIRTUAL_READY_REPEAT_S,
    BoardConfig,
    BoardCore,
    BoardEvent,
)
from bench.errors import BenchError
from bench.protocol import LineFramer
from companion.vehicle import Vehicle

FAULT_KINDS = ("unplug", "garbage", "truncated", "stuck", "late")
IDLE_POLL_S = 0.05
"""Longest wait of the serve loop when nothing is scheduled (it also wakes on input)."""
MS_PER_S = 1000.0
OUTBOX_LIMIT_BYTES = 16384
"""Like a UART with nobody listening, output beyond this is dropped."""


class RigError(BenchError):
    """The virtual rig cannot start or was given a bad option."""


@dataclass
class RigOptions:
    """How a virtual rig behaves. ``faults`` holds (kind, seconds after the first ARM)."""

    seed: int = 1
    time_scale: float = 1.0
    """Physics seconds per board second (> 1 runs lags and creep faster, for quick tests)."""
    faults: list[tuple[str, float]] = field(default_factory=list)
    late_s: float = 1.0
    events_path: Path | None = None
    fields: str = "RVIT"
    supports_load: bool = True
    lockstep: bool = False
    """The board's clock advances only by the host's ``STEP`` lines (``bench calibrate
    --window-clock step``), so the same seed gives the same samples whatever the load of
    the machine; otherwise it runs in real time."""


class VirtualRig:
    """A rig on a pseudo-terminal; :attr:`port` is the path a client opens."""

    def __init__(self, vehicle: Vehicle, options: RigOptions | None = None) -> None:
        self.options = options or RigOptions()
        for kind, _ in self.options.faults:
            if kind not in FAULT_KINDS:
                raise RigError(f"unknown fault {kind!r}; choose from {', '.join(FAULT_KINDS)}")
        if not self.options.time_scale > 0:
            raise RigError(f"time scale must be > 0, got {self.options.time_scale}")
        self._rng = np.random.default_rng(self.options.seed)
        self.truth = rig_model.make_rig_truth(vehicle, self._rng)
        self.board = BoardCore(
            BoardConfig(
                motors=self.truth.motors,
                sensors_per_motor=self.truth.sensors_per_motor,
                r_m_ohm=self.truth.r_m_ohm,
                adc_max=self.truth.adc_max,
                pwm_min_us=int(vehicle.pwm_min_us),
                pwm_max_us=int(vehicle.pwm_max_us),
                fields=self.options.fields,
                supports_load=self.options.supports_load,
                ready_repeat_s=VIRTUAL_READY_REPEAT_S,
                firmware=LOCKSTEP_FIRMWARE_NAME if self.options.lockstep else FIRMWARE_NAME,
                lockstep=self.options.lockstep,
            )
        )
        self.state = rig_model.initial_rig_state(self.truth)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self.events: list[dict] = []
        self._events_lock = threading.Condition()
        """Guards :attr:`events`; notified at each new event (:meth:`wait_for_events`)."""
        self._events_file = (
            open(self.options.events_path, "a", encoding="utf-8")  # noqa: SIM115
            if self.options.events_path
            else None
        )
        self._pending: list[str] = []
        self._pending_lock = threading.Lock()
        self._stop = threading.Event()
        self._close_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._board_s = 0.0
        self._last_phys_s = 0.0
        self._first_arm_s: float | None = None
        self._scheduled = sorted(self.options.faults, key=lambda f: f[1])
        self._stuck: dict[int, int] = {}
        self._late_until_s = -1.0
        self._truncate_next = False
        self._plates_pending = False
        self._outbox = bytearray()
        self.closed = False

    # -- public -----------------------------------------------------------------------
    def now_s(self) -> float:
        """Board time in seconds since the rig started (in lock-step, the time the host's
        ``STEP`` lines have run)."""
        if self.options.lockstep:
            return self._board_s
        return time.monotonic() - self._t0

    def inject(self, kind: str) -> None:
        """Inject a fault now (thread-safe); see :data:`FAULT_KINDS`."""
        if kind not in FAULT_KINDS:
            raise RigError(f"unknown fault {kind!r}; choose from {', '.join(FAULT_KINDS)}")
        with self._pending_lock:
            self._pending.append(kind)

    def place_weights(self, grams: float | None) -> None:
        """What a user's hands do on a manual rig: put ``grams`` on every sensor (None: take
        the weights off and put the motor plates back). The weights come off before the
        plates go back: the sensors unload for a physics step, then the plates load them
        from zero (so their hysteresis is on the loading branch, as after an automatic
        ``LOAD,0``)."""
        self.board.load_g = 0.0 if grams is None else grams
        self._plates_pending = grams is None

    def start(self) -> VirtualRig:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve, name="virtual-rig", daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask the serve loop to end (safe from a signal handler); it stops within 50 ms."""
        self._stop.set()

    def stop(self) -> None:
        """Stop serving, stop the motors, close the pty."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._close()

    def __enter__(self) -> VirtualRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def events_of(self, kind: str) -> list[dict]:
        """Recorded events of one kind, in order."""
        with self._events_lock:
            return [e for e in self.events if e["kind"] == kind]

    def wait_for_events(self, ready: Callable[[list[dict]], object], timeout_s: float) -> bool:
        """Wait, woken by each new event, until ``ready`` (given the recorded events) is
        truthy, for at most ``timeout_s`` of host time; whether it is."""
        with self._events_lock:
            return bool(self._events_lock.wait_for(lambda: ready(self.events), timeout_s))

    def stop_latency_s(self, fault_kind: str) -> float | None:
        """Seconds from the first injected ``fault_kind`` to the next motor stop, or None."""
        with self._events_lock:
            events = list(self.events)
        t_fault = next(
            (e["t_s"] for e in events if e["kind"] == "fault" and e["fault"] == fault_kind), None
        )
        if t_fault is None:
            return None
        stop = next(
            (e["t_s"] for e in events if e["kind"] == "motor_stop" and e["t_s"] >= t_fault), None
        )
        return None if stop is None else stop - t_fault

    # -- loop -------------------------------------------------------------------------
    def serve(self) -> None:
        """Run until :meth:`stop` or an ``unplug`` fault; a deadline loop, woken by input.
        In lock-step the board's clock stands between the host's ``STEP`` lines."""
        framer = LineFramer()
        self._last_phys_s = self.now_s()
        while not self._stop.is_set() and not self.closed:
            now = self.now_s()
            if self.options.lockstep:
                deadline = now + IDLE_POLL_S
            else:
                deadline = min(
                    self.board.next_deadline_s(), now + IDLE_POLL_S, self._next_fault_s()
                )
            try:
                ready, _, _ = select.select([self._master], [], [], max(0.0, deadline - now))
            except (OSError, ValueError):
                break
            now = self.now_s()
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:  # BlockingIOError included: nothing after all
                    data = b""
                for line in framer.feed(data):
                    out, events = self.board.on_line(line, now)
                    self._send(b"".join(out))
                    self._record(events)
            if self.options.lockstep:
                if self.board.step_s > 0:
                    self._run_step()
            else:
                self._advance_to(now)
            self._flush()
        self._close()

    def _run_step(self) -> None:
        """Run the board's clock through a ``STEP`` (every deadline on the way, the physics
        in steps of the stream period), then ACK it. Nothing is dropped: the output waits
        for the host to read it."""
        end_s = round((self._board_s + self.board.step_s) * MS_PER_S) / MS_PER_S
        while not self._stop.is_set() and not self.closed:
            t = min(max(self.board.next_deadline_s(), self._board_s), self._next_fault_s(), end_s)
            self._board_s = t
            self._advance_to(t)
            self._flush(wait=True)
            if t >= end_s:
                break
        if not self.closed:
            self._send(self.board.step_done(self._board_s))

    def _advance_to(self, now: float) -> None:
        """Faults, the board's periodic work, the physics and a sample due at ``now``."""
        self._apply_faults(now)
        if self.closed:
            return
        out, events = self.board.tick(now)
        self._send(b"".join(out))
        self._record(events)
        dt = (now - self._last_phys_s) * self.options.time_scale
        self.state = rig_model.advance(
            self.truth,
            self.state,
            np.array(self.board.pwm_us, dtype=float),
            self.board.armed,
            dt,
            self.board.load_g,
        )
        if self._plates_pending:
            self.board.load_g, self._plates_pending = None, False
        self._last_phys_s = now
        if self.board.sample_due(now):
            self._emit_sample(now)

    def _emit_sample(self, now: float) -> None:
        if now < self._late_until_s:
            return
        reading = rig_model.read(self.truth, self.state, self.board.active_motor, self._rng)
        adc = list(reading.adc)
        for sensor, value in self._stuck.items():
            adc[sensor] = value
        extra = {
            "rpm": reading.rpm,
            "voltage_mv": reading.voltage_mv,
            "current_ma": reading.current_ma,
            "torque_unm": reading.torque_unm,
        }
        line = self.board.sample_line(now, tuple(adc), extra)
        if self._truncate_next:
            self._truncate_next = False
            line = line[: line.rfind(b"*")] + b"\n"
        self._send(line)

    # -- faults -----------------------------------------------------------------------
    def _next_fault_s(self) -> float:
        if not self._scheduled or self._first_arm_s is None:
            return float("inf")
        return self._first_arm_s + self._scheduled[0][1]

    def _apply_faults(self, now: float) -> None:
        with self._pending_lock:
            kinds, self._pending = self._pending, []
        while self._scheduled and now >= self._next_fault_s():
            kinds.append(self._scheduled.pop(0)[0])
        for kind in kinds:
            self._record([BoardEvent("fault", now, {"fault": kind})])
            if kind == "unplug":
                self._record(self.board.link_lost(now))
                self._close()
                return
            if kind == "garbage":
                noise = self._rng.integers(0, 256, 24, dtype=np.uint8).tobytes()
                self._send(noise.replace(b"\n", b"?") + b"\n")
            elif kind == "truncated":
                self._truncate_next = True
            elif kind == "stuck":
                motor = max(self.board.active_motor, 1)
                sensor = (motor - 1) * self.truth.sensors_per_motor
                reading = rig_model.read(self.truth, self.state, motor, self._rng)
                self._stuck[sensor] = reading.adc[sensor]
            elif kind == "late":
                self._late_until_s = now + self.options.late_s

    # -- io ---------------------------------------------------------------------------
    def _record(self, events: list[BoardEvent]) -> None:
        for ev in events:
            if ev.kind == "arm" and self._first_arm_s is None:
                self._first_arm_s = ev.t_s
            # mono_s (the system's monotonic clock) lets another process time the events.
            entry = {
                "kind": ev.kind,
                "t_s": round(ev.t_s, 6),
                "mono_s": round(ev.t_s + self._t0, 6),
                **ev.detail,
            }
            with self._events_lock:
                self.events.append(entry)
                self._events_lock.notify_all()
                if self._events_file is not None:
                    self._events_file.write(json.dumps(entry) + "\n")
                    self._events_file.flush()

    def _send(self, data: bytes) -> None:
        if data and not self.closed:
            self._outbox += data
            if len(self._outbox) > OUTBOX_LIMIT_BYTES:
                self._outbox.clear()

    def _flush(self, wait: bool = False) -> None:
        """Write what the pty takes; with ``wait``, until the outbox is empty (a lock-step
        rig waits for its host to read instead of dropping samples)."""
        while self._outbox and not self.closed:
            try:
                written = os.write(self._master, self._outbox)
            except BlockingIOError:
                written = 0
            except OSError:
                return
            del self._outbox[:written]
            if not wait or self._stop.is_set():
                return
            if self._outbox:
                with contextlib.suppress(OSError, ValueError):
                    select.select([], [self._master], [], IDLE_POLL_S)

    def _close(self) -> None:
        with self._close_lock:
            if self.closed:
                return
            self.closed = True
            self._record(self.board.link_lost(self.now_s()))
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
            with self._events_lock:
                if self._events_file is not None:
                    self._events_file.close()
                    self._events_file = None

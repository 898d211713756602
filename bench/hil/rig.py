"""The rig's real firmware in the loop: the sketch's ELF on a simulated ATmega (simavr).

The board's UART is a pseudo-terminal (:attr:`FirmwareRig.port`) that ``bench`` opens like
a USB serial port. The physics is the virtual rig's own (:mod:`bench.rig_model`,
:mod:`bench.fsr`): every :data:`PHYSICS_STEP_US` of board time the harness (simrig.c) sends
the pulse widths measured on the ESC pins, this shell advances the motors and the FSR-402
pucks by that much board time and answers with the ADC count each analog input reads.

Board time (the simulated CPU's cycles) is the clock of everything here: the simulator runs
slower than the wall clock on a busy machine, never faster, so timing checks use board time
(:meth:`FirmwareRig.wait_board_s`, the ``t_s`` of :attr:`FirmwareRig.events`).

The firmware has no load changer (LOAD gets ``ERR,UNSUPPORTED``), so known loads are placed
on command (:meth:`FirmwareRig.place_weights`), as a user's hands do on a manual rig.

Events (``kind``): ``pulse`` (an ESC's pulse width changed: ``motor``, ``pwm_us``, at the
falling edge of the first pulse of the new width), ``motor_stop`` (the first pulse at the
minimum after a higher one), ``host_line`` (a line from the host reached the UART), ``load``.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import rig_model
from bench.hil.build import BOARDS, DEFAULT_BOARD, build_firmware, build_simulator
from bench.rig import RigError
from companion.vehicle import Vehicle

PHYSICS_STEP_US = 2000
"""Board time between two physics steps (the ADC inputs change at this rate)."""
PULSE_JITTER_US = 10.0
"""Width changes up to this are interrupt latency on the pin, not a new command."""
MOTOR_OFF_MARGIN_US = 20.0
"""A pulse within this of the minimum is the motor-off command: an ESC's dead band (2 %
of the range), which also covers the interrupt latency of the firmware's software pulses."""
ESC_SIGNAL_TIMEOUT_US = 60000.0
"""An ESC without a pulse for three 50 Hz frames stops its motor."""
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 5.0


@dataclass
class FirmwareRigOptions:
    """How a firmware-in-the-loop rig is set up."""

    seed: int = 1
    time_scale: float = 1.0
    """Physics seconds per board second (> 1 settles the motors and sensors faster)."""
    events_path: Path | None = None
    board: str = DEFAULT_BOARD
    build_dir: Path | None = None
    step_us: int = PHYSICS_STEP_US


@dataclass(frozen=True)
class StepReport:
    """One line of the harness: board time and, per ESC, its last complete pulse."""

    t_us: float
    widths_us: tuple[float, ...]
    pulse_end_us: tuple[float, ...]
    host_lines: int
    last_line_us: float


def parse_step(line: str, escs: int) -> StepReport:
    """``S <t_us> (<width_us> <end_us>)*escs <lines> <last_line_us>`` -> a report."""
    fields = line.split()
    if len(fields) != 4 + 2 * escs or fields[0] != "S":
        raise RigError(f"harness sent an unexpected line: {line.strip()[:80]!r}")
    values = [float(v) for v in fields[1:]]
    pairs = values[1 : 1 + 2 * escs]
    return StepReport(
        t_us=values[0],
        widths_us=tuple(pairs[0::2]),
        pulse_end_us=tuple(pairs[1::2]),
        host_lines=int(values[-2]),
        last_line_us=values[-1],
    )


def esc_commands_us(report: StepReport, pwm_min_us: float) -> np.ndarray:
    """What each ESC obeys: its last pulse width to the microsecond, the minimum within
    :data:`MOTOR_OFF_MARGIN_US` of it (an ESC's dead band) or with no recent pulse."""
    out = np.full(len(report.widths_us), float(pwm_min_us))
    for i, (width, end) in enumerate(zip(report.widths_us, report.pulse_end_us, strict=True)):
        fresh = report.t_us - end <= ESC_SIGNAL_TIMEOUT_US
        if fresh and width > pwm_min_us + MOTOR_OFF_MARGIN_US:
            out[i] = round(width)
    return out


class FirmwareRig:
    """The firmware on a simulated board behind a pty; :attr:`port` is what a client opens."""

    def __init__(self, vehicle: Vehicle, options: FirmwareRigOptions | None = None) -> None:
        self.options = options or FirmwareRigOptions()
        if not self.options.time_scale > 0:
            raise RigError(f"time scale must be > 0, got {self.options.time_scale}")
        if self.options.board not in BOARDS:
            raise RigError(f"board {self.options.board!r}: choose from {', '.join(BOARDS)}")
        self.board = BOARDS[self.options.board]
        self._rng = np.random.default_rng(self.options.seed)
        self.truth = rig_model.make_rig_truth(vehicle, self._rng)
        if self.truth.sensors.count > self.board.analog_inputs or self.truth.motors > len(
            self.board.esc_pins
        ):
            raise RigError(f"the {self.board.name} has too few pins for this rig")
        self.state = rig_model.initial_rig_state(self.truth)
        self.elf = build_firmware(self.board.name, self.options.build_dir)
        simulator = build_simulator(self.options.build_dir)
        self.events: list[dict] = []
        self._lock = threading.Condition()
        self._events_file = (
            open(self.options.events_path, "a", encoding="utf-8")  # noqa: SIM115
            if self.options.events_path
            else None
        )
        self.load_g: float | None = None
        self._plates_pending = False
        self.board_s = 0.0
        self.widths_us: tuple[float, ...] = ()
        self._recorded_us = [0.0] * self.truth.motors
        self._host_lines = 0
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115
        self._stderr_tail = ""
        self._proc = subprocess.Popen(
            [
                str(simulator),
                str(self.elf),
                self.board.mcu,
                str(self.board.f_cpu_hz),
                ",".join(self.board.esc_pins[: self.truth.motors]),
                str(self.truth.sensors.count),
                str(self.options.step_us),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
        )
        first = self._proc.stdout.readline() if self._proc.stdout else ""
        if not first.startswith("PORT "):
            self.stop()
            raise RigError(f"the simulator did not start: {self.harness_error() or first!r}")
        self.port = first.split(maxsplit=1)[1].strip()
        self._started_mono_s = time.monotonic()
        self.closed = False
        self._stop_requested = threading.Event()
        self._thread = threading.Thread(target=self.serve, name="firmware-rig", daemon=True)

    # -- public -----------------------------------------------------------------------
    def start(self) -> FirmwareRig:
        """Run the physics in a background thread (the board runs from construction, but
        waits for its first physics answer)."""
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Ask :meth:`serve` to return at its next step (safe from a signal handler)."""
        self._stop_requested.set()

    def __enter__(self) -> FirmwareRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def place_weights(self, grams: float | None) -> None:
        """Put ``grams`` on every sensor (plates lifted off). None takes the weights off and
        puts the plates back as hands do: the sensors unload for a physics step, then the
        plates load them from zero (so their hysteresis is on the loading branch)."""
        with self._lock:
            self.load_g = 0.0 if grams is None else grams
            self._plates_pending = grams is None
            self._record({"kind": "load", "t_s": self.board_s, "g": grams})

    def wait_board_s(self, t_s: float, timeout_s: float = 60.0) -> bool:
        """Block until board time reaches ``t_s`` (False on the wall-clock timeout)."""
        with self._lock:
            return self._lock.wait_for(
                lambda: self.board_s >= t_s or self.closed, timeout=timeout_s
            ) and (self.board_s >= t_s)

    def wait_event(
        self,
        kind: str,
        match: Callable[[dict], bool],
        after_s: float = 0.0,
        timeout_s: float = 60.0,
    ) -> dict:
        """The first ``kind`` event at or after board time ``after_s`` that ``match`` accepts;
        raises :class:`RigError` if none comes within ``timeout_s`` of wall time."""

        def found() -> dict | None:
            for event in self.events:
                if event["kind"] == kind and event["t_s"] >= after_s and match(event):
                    return event
            return None

        with self._lock:
            if not self._lock.wait_for(lambda: found() is not None or self.closed, timeout_s):
                raise RigError(f"no {kind} event after {after_s:.3f} s of board time")
            event = found()
        if event is None:
            raise RigError(f"the simulator ended before a {kind} event")
        return event

    def events_of(self, kind: str) -> list[dict]:
        """Recorded events of one kind, in order."""
        with self._lock:
            return [e for e in self.events if e["kind"] == kind]

    def speed_cycles_per_s(self) -> float:
        """Simulated CPU cycles per wall second since the board started."""
        wall_s = time.monotonic() - self._started_mono_s
        return self.board_s * self.board.f_cpu_hz / wall_s if wall_s > 0 else 0.0

    def stop(self) -> None:
        """End the simulator (closing its input ends it) and the physics thread."""
        with contextlib.suppress(OSError, ValueError):
            if self._proc.stdin:
                self._proc.stdin.close()
        try:
            self._proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=STOP_TIMEOUT_S)
        with self._lock:
            self._close_clock()
            if self._events_file is not None:
                self._events_file.close()
                self._events_file = None
        self._stderr_tail = self.harness_error()
        self._stderr.close()

    def running(self) -> bool:
        """True while the simulator runs."""
        return self._proc.poll() is None

    # -- loop -------------------------------------------------------------------------
    def serve(self) -> None:
        """Answer the simulator's steps until it ends or :meth:`request_stop`."""
        assert self._proc.stdout is not None and self._proc.stdin is not None
        last_us = 0.0
        try:
            for line in self._proc.stdout:
                if self._stop_requested.is_set():
                    break
                report = parse_step(line, self.truth.motors)
                commands = esc_commands_us(report, self.truth.pwm_min_us)
                dt_s = (report.t_us - last_us) * 1e-6 * self.options.time_scale
                last_us = report.t_us
                with self._lock:
                    load_g = self.load_g
                    if self._plates_pending:
                        self.load_g, self._plates_pending = None, False
                self.state = rig_model.advance(self.truth, self.state, commands, True, dt_s, load_g)
                reading = rig_model.read(self.truth, self.state, 0, self._rng)
                self._proc.stdin.write("A " + " ".join(map(str, reading.adc)) + "\n")
                self._proc.stdin.flush()
                self._observe(report)
        except (OSError, ValueError, RigError):
            pass  # the simulator went away (stop), or sent what it should not
        with self._lock:
            self._close_clock()

    def _close_clock(self) -> None:
        """Mark the simulator ended (the lock is held): waits for board time end."""
        self.closed = True
        self._lock.notify_all()

    def _observe(self, report: StepReport) -> None:
        with self._lock:
            self.board_s = report.t_us * 1e-6
            self.widths_us = report.widths_us
            for i, width in enumerate(report.widths_us):
                before = self._recorded_us[i]
                if width <= 0 or abs(width - before) <= PULSE_JITTER_US:
                    continue
                t_s = report.pulse_end_us[i] * 1e-6
                self._record({"kind": "pulse", "t_s": t_s, "motor": i + 1, "pwm_us": width})
                off = self.truth.pwm_min_us + MOTOR_OFF_MARGIN_US
                if width <= off < before:
                    self._record({"kind": "motor_stop", "t_s": t_s, "motor": i + 1})
                self._recorded_us[i] = width
            if report.host_lines != self._host_lines:
                self._host_lines = report.host_lines
                self._record({"kind": "host_line", "t_s": report.last_line_us * 1e-6})
            self._lock.notify_all()

    def _record(self, event: dict) -> None:
        """Append an event (the lock is held); mono_s lets another process time it."""
        event = {**event, "t_s": round(event["t_s"], 6), "mono_s": round(time.monotonic(), 6)}
        self.events.append(event)
        if self._events_file is not None:
            self._events_file.write(json.dumps(event) + "\n")
            self._events_file.flush()

    def harness_error(self) -> str:
        """The end of what the simulator wrote on stderr (why it stopped, if it did)."""
        if self._stderr.closed:
            return self._stderr_tail
        with contextlib.suppress(OSError, ValueError):
            self._stderr.seek(0)
            return self._stderr.read().strip()[-400:]
        return ""

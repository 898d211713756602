"""The serial client against the virtual rig on a real pty: limits, ramps, keepalive, exits."""

import itertools
import os
import select
import threading
import time
import tty

import numpy as np
import pytest
from waiting import PATIENT_LINK, WAIT_S, wait_for

from bench import protocol as p
from bench.board import WATCHDOG_S, BoardConfig, BoardCore
from bench.client import HEARTBEAT_STALE_S, BenchClient, Limits
from bench.errors import (
    HandshakeError,
    LimitError,
    WatchdogTrippedError,
)
from bench.rig import RigOptions, VirtualRig
from companion.vehicle import default_truth_path, load_vehicle

BUSY_BEYOND_WATCHDOG_S = 0.2
"""How far past the watchdog time the busy main thread stays quiet (well under
HEARTBEAT_STALE_S - WATCHDOG_S, after which the keepalive would rightly stop)."""


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_truth_path())


@pytest.fixture
def rig(vehicle):
    with VirtualRig(vehicle, RigOptions(time_scale=10)) as rig:
        yield rig


def _client(rig, **limits):
    client = BenchClient.open(rig.port, Limits(**limits), log=lambda text: None, **PATIENT_LINK)
    client.stream(2)
    return client


def _wait_stopped(rig, motor):
    return wait_for(lambda: rig.board.pwm_us[motor - 1] == 1000 and not rig.board.armed)


def test_pwm_above_the_limit_is_refused_and_stops_the_motor(rig):
    with _client(rig, pwm_max_us=1600, slew_us_s=10000) as client:
        client.arm()
        client.ramp_to(1, 1500)
        with pytest.raises(LimitError, match="1700 us"):
            client.set_pwm(1, 1700)
        assert _wait_stopped(rig, 1)


def test_current_limit_breach_stops_the_motor(rig):
    with _client(rig, max_current_a=3.0, slew_us_s=5000) as client:
        client.arm()
        with pytest.raises(LimitError, match="current"):
            client.ramp_to(1, 1800)
            client.collect(0.5)
        assert _wait_stopped(rig, 1)


def test_ramp_respects_the_slew_limit(rig):
    with _client(rig, slew_us_s=2000) as client:
        client.arm()
        seen = []
        client.ramp_to(1, 1400, seen.append)
        seen += client.collect(0.05)
        pwms = [ts.sample.pwm_us for ts in seen]
        rising_ms = [ts.sample.t_ms for ts in seen if 1000 < ts.sample.pwm_us < 1400]
        # 40 us per 20 ms of board time: the 9 steps below the top span 160 ms of it
        assert rising_ms[-1] - rising_ms[0] >= (400 / 40 - 2) * 20
        assert max(abs(b - a) for a, b in itertools.pairwise(pwms)) <= 2000 * 0.02
        assert pwms[-1] == 1400


def test_leaving_the_with_block_by_ctrl_c_stops_the_motor(rig):
    with pytest.raises(KeyboardInterrupt), _client(rig, slew_us_s=10000) as client:
        client.arm()
        client.ramp_to(2, 1500)
        raise KeyboardInterrupt
    assert _wait_stopped(rig, 2)
    assert any(e["cause"] == "pwm_min" for e in rig.events_of("motor_stop"))


def test_keepalive_feeds_the_watchdog_while_the_main_thread_is_briefly_busy(rig):
    with _client(rig, slew_us_s=10000) as client:
        client.arm()
        client.ramp_to(1, 1300)
        commanded_s = rig.now_s()
        # The main thread computing, not talking to the board, until the board has gone
        # past its watchdog time since the last command: only the keepalive fed it.
        wait_for(lambda: rig.now_s() - commanded_s > WATCHDOG_S + BUSY_BEYOND_WATCHDOG_S)
        client.collect(0.05)
        assert rig.board.armed and rig.board.pwm_us[0] == 1300
        assert not rig.events_of("watchdog")


def test_a_hung_main_thread_lets_the_board_watchdog_stop_the_motor(rig):
    with _client(rig, slew_us_s=10000) as client:
        client.arm()
        client.ramp_to(1, 1300)
        # The main thread hangs: the keepalive stops after HEARTBEAT_STALE_S, and the board's
        # watchdog WATCHDOG_S later.
        assert wait_for(lambda: rig.events_of("watchdog"), HEARTBEAT_STALE_S + WAIT_S)
        with pytest.raises(WatchdogTrippedError, match="watchdog"):
            client.collect(0.1)
        assert rig.board.pwm_us[0] == 1000
        (watchdog,) = rig.events_of("watchdog")
        assert watchdog["t_s"] - watchdog["last_valid_s"] >= WATCHDOG_S


def test_no_board_on_the_port_is_a_handshake_error():
    master, slave = os.openpty()
    try:
        with pytest.raises(HandshakeError, match="no answer"):
            BenchClient.open(os.ttyname(slave), ready_timeout_s=0.1, log=lambda text: None)
    finally:
        os.close(master)
        os.close(slave)


class _DeafFirstBoard:
    """A board on a real pty that misses the first HELLO (as one resetting does), starts
    the port with a torn line, and answers the next HELLO; it holds a 7 ms stream."""

    def __init__(self, vehicle):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.hellos = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        framer = p.LineFramer()
        board = BoardCore(BoardConfig(fields="", link_baud=115200))
        os.write(self.master, b"rust-rig-ino*72\n")
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            for line in framer.feed(os.read(self.master, 4096)):
                if line.startswith(b"$HELLO"):
                    self.hellos += 1
                    if self.hellos == 1:
                        continue
                out, _ = board.on_line(line, 0.0)
                os.write(self.master, b"".join(out))

    def close(self):
        self._stop.set()
        self._thread.join(timeout=1)
        os.close(self.master)
        os.close(self.slave)


def test_the_client_repeats_hello_until_the_board_answers_and_takes_its_stream_period(
    vehicle,
):
    board = _DeafFirstBoard(vehicle)
    logs = []
    try:
        with BenchClient.open(board.port, ready_timeout_s=3.0, log=logs.append) as client:
            assert client.info.fields == ""
            assert client.link_period_ms() == 7
            assert client.stream(2) == 7 and client.stream_period_ms == 7
        assert board.hellos >= 2
        assert any("holds 7 ms" in text for text in logs)
    finally:
        board.close()


SECOND_READY_TIMEOUT_S = 30.0


def test_a_second_session_opens_without_waiting_for_ready(rig):
    with _client(rig):
        pass
    opened = time.monotonic()
    with BenchClient.open(
        rig.port, ready_timeout_s=SECOND_READY_TIMEOUT_S, log=lambda text: None
    ) as client:
        assert client.info is not None
    # The board sends READY only until the first HELLO: the client no longer waits for one
    # (it used to wait its whole READY timeout here). A timeout far longer than any busy
    # machine's delay tells the two apart without a tight wall-clock bound.
    assert time.monotonic() - opened < SECOND_READY_TIMEOUT_S / 2


class _SlowClockBoard:
    """A board on a real pty whose clock runs at a quarter of the wall clock's speed, as a
    simulated board on a busy machine: its samples are stamped with its own time."""

    WALL_PER_BOARD = 4.0

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.board = BoardCore(BoardConfig(fields=""))
        self.board_ms = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        framer = p.LineFramer()
        next_wall_s = time.monotonic()
        while not self._stop.is_set():
            period_ms = round(1000 * self.board.stream_period_s) or 10
            ready, _, _ = select.select(
                [self.master], [], [], max(0.0, next_wall_s - time.monotonic())
            )
            if ready:
                for line in framer.feed(os.read(self.master, 4096)):
                    out, _ = self.board.on_line(line, self._now_s())
                    os.write(self.master, b"".join(out))
            if time.monotonic() >= next_wall_s:
                # one sample period of board time per WALL_PER_BOARD periods of wall time
                self.board_ms += period_ms
                next_wall_s += period_ms / 1000 * self.WALL_PER_BOARD
                if self.board.stream_period_s:
                    os.write(self.master, self.board.sample_line(self._now_s(), self._adc(), {}))

    def _now_s(self):
        """Board seconds, half a millisecond into the tick (so the stamp is the tick)."""
        return (self.board_ms + 0.5) / 1000

    def _adc(self):
        """Counts that change from sample to sample, as a live sensor's do."""
        return (500 + self.board_ms // 10 % 3,) * 8

    def close(self):
        self._stop.set()
        self._thread.join(timeout=1)
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def slow_board():
    board = _SlowClockBoard()
    yield board
    board.close()


def test_windows_are_timed_by_the_boards_stamps_and_share_no_sample(slow_board):
    with BenchClient.open(slow_board.port, log=lambda text: None, **PATIENT_LINK) as client:
        client.stream(10)
        client.collect(0.05)
        first = client.collect(0.1)
        second = client.collect(0.1)
    stamps = [ts.sample.t_ms for ts in first + second]
    # Each window holds at least its 100 ms of board time (10 samples), however slowly the
    # board runs in wall time (timed by the host it would get 3), and together they hold
    # every sample once.
    assert len(first) >= 10 and len(second) >= 10
    assert set(np.diff(stamps)) == {10}


def test_a_ramp_holds_the_slew_limit_in_board_time_on_a_slow_board(slow_board):
    with BenchClient.open(
        slow_board.port, Limits(slew_us_s=1000), log=lambda text: None, **PATIENT_LINK
    ) as c:
        c.stream(10)
        c.arm()
        seen = []
        c.ramp_to(1, 1200, seen.append)
        seen += c.collect(0.03)
    t_ms = [ts.sample.t_ms for ts in seen if ts.sample.pwm_us > 1000]
    pwm = [ts.sample.pwm_us for ts in seen if ts.sample.pwm_us > 1000]
    # 20 us per 20 ms of board time: the last step came 180 ms of board time after the first
    assert pwm[-1] == 1200
    assert t_ms[pwm.index(1200)] - t_ms[0] >= 180

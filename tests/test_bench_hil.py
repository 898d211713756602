"""The rig's real firmware in the loop: the sketch built with Debian's AVR toolchain, run on a
simulated ATmega (simavr) behind a real pty, spoken to by ``bench`` and by raw lines.

Timing is judged in board time (the simulated CPU's), never in wall time: the simulator runs
slower than real time on a busy machine. Skipped, with the reason, where the Debian packages
are absent (.ci/run installs them)."""

import json
import shutil
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench import protocol as p
from bench.board import WATCHDOG_S
from bench.client import Limits
from bench.hil.build import BOARDS, FIRMWARE_DIR, BuildError, build_firmware, missing_tools
from bench.hil.hands import (
    PROMPT_END,
    HandsCommandError,
    command_for,
    parse_command,
    weights_asked,
)
from bench.hil.raw import REPLY_WAIT_S, RawLink, watchdog_trial
from bench.hil.rig import (
    PULSE_JITTER_US,
    FirmwareRig,
    FirmwareRigOptions,
    StepReport,
    esc_commands_us,
    parse_step,
)
from bench.hil.timing import BoardWindows, open_slow_client, slow_link_options
from bench.rig import RigOptions, VirtualRig
from bench.sweep import read_log
from companion.vehicle import default_truth_path, load_vehicle

MISSING = missing_tools()
needs_toolchain = pytest.mark.skipif(MISSING is not None, reason=str(MISSING))
BENCH = [sys.executable, "-m", "bench.cli"]
SERVO_FRAME_S = 0.020
CALIBRATE_TIMEOUT_S = 400.0
ELF_MACHINE_AVR = 83


# -- pure parts ---------------------------------------------------------------------------


def test_a_harness_step_line_parses_into_widths_and_times():
    report = parse_step("S 2000.0 1500.56 1990.0 999.75 1991.0 3 1500.5\n", 2)
    assert report.t_us == 2000.0
    assert report.widths_us == (1500.56, 999.75)
    assert report.pulse_end_us == (1990.0, 1991.0)
    assert (report.host_lines, report.last_line_us) == (3, 1500.5)


def test_escs_obey_the_pulse_but_stop_in_their_dead_band_and_without_pulses():
    report = StepReport(100000.0, (1500.6, 1004.0, 1600.0), (99000.0, 99000.0, 10000.0), 0, 0.0)
    assert list(esc_commands_us(report, 1000.0)) == [1501.0, 1000.0, 1000.0]


@pytest.mark.parametrize(
    ("prompt", "expected"),
    [
        ("bench: Add weights so that 150 g rests on every sensor, then press Enter", (True, 150)),
        ("Remove weights so that 50 g rests on every sensor, then press Enter", (True, 50.0)),
        ("Remove every weight, put the motor plates back, then press Enter", (True, None)),
        ("[####......] 3/14 150 g up", (False, None)),
    ],
)
def test_the_hands_read_what_a_weight_prompt_asks(prompt, expected):
    assert weights_asked(prompt) == expected


@given(st.none() | st.floats(min_value=0, max_value=1e5, allow_nan=False))
def test_a_weight_command_round_trips(grams):
    assert parse_command(command_for(grams)) == grams


@pytest.mark.parametrize("line", ["load", "load -5", "load heavy", "unload 5", "load 5 6"])
def test_a_bad_weight_command_is_refused_in_one_line(line):
    with pytest.raises(HandsCommandError, match="load"):
        parse_command(line)


# -- build --------------------------------------------------------------------------------


@needs_toolchain
@pytest.mark.parametrize("board", sorted(BOARDS))
def test_the_sketch_builds_for_each_board_into_an_avr_elf(board):
    elf = build_firmware(board)
    header = elf.read_bytes()[:20]
    assert header[:4] == b"\x7fELF"
    assert int.from_bytes(header[18:20], "little") == ELF_MACHINE_AVR


@needs_toolchain
def test_a_warning_in_the_sketch_fails_the_build(tmp_path):
    sketch = tmp_path / "sketch"
    sketch.mkdir()
    text = (FIRMWARE_DIR / "thrust_rig.ino").read_text()
    (sketch / "thrust_rig.ino").write_text(text + "\nint unusedValue(int x) { int y; return x; }\n")
    out = tmp_path / "build"
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), f"SKETCH_DIR={sketch}/", f"BUILD_DIR={out}",
         "BOARD=uno", f"{out}/uno/thrust_rig.o"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode != 0
    assert "unused" in proc.stderr and "error" in proc.stderr


def test_an_unknown_board_is_a_build_error():
    with pytest.raises(BuildError, match="choose from"):
        build_firmware("leonardo")


# -- the simulated board ------------------------------------------------------------------


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_truth_path())


@pytest.fixture(scope="module")
def firmware_rig(vehicle):
    if MISSING is not None:
        pytest.skip(MISSING)
    with FirmwareRig(vehicle, FirmwareRigOptions(time_scale=10)) as rig:
        yield rig


def _line(body: str) -> bytes:
    return p.frame(body)


# (raw line, expected reply code or ACK) for every command and error of the protocol, in a
# session that starts before HELLO. ``None`` is no reply.
EXCHANGE = [
    (_line("ARM"), ("ERR", "NO_SESSION")),
    (_line("FOO,1"), ("ERR", "UNKNOWN")),
    (_line("HELLO,2"), ("ERR", "VERSION")),
    (_line("HELLO,x"), ("ERR", "MALFORMED")),
    (_line("HELLO,1"), ("VER", None)),
    (b"$ARM*00\n", ("ERR", "CHECKSUM")),
    (b"$ARM\n", ("ERR", "TRUNCATED")),
    (b"ARM*5E\n", ("ERR", "FRAMING")),
    (b"$ARM*5E00\n", ("ERR", "FRAMING")),
    (_line("ARM,1"), ("ERR", "MALFORMED")),
    (_line("PWM,1,1100"), ("ERR", "NOT_ARMED")),
    (_line("ARM"), ("ACK", ("ARM",))),
    (_line("PWM,1,2100"), ("ERR", "RANGE")),
    (_line("PWM,5,1100"), ("ERR", "RANGE")),
    (_line("PWM,1,abc"), ("ERR", "MALFORMED")),
    (_line("PWM,1,1100"), ("ACK", ("PWM", "1", "1100"))),
    (_line("PWM,2,1100"), ("ERR", "BUSY")),
    (_line("LOAD,50"), ("ERR", "UNSUPPORTED")),
    (_line("LOAD,heavy"), ("ERR", "MALFORMED")),
    (_line("STREAM,0"), ("ACK", ("STREAM", "0"))),
    (_line("STREAM,x"), ("ERR", "MALFORMED")),
    (_line("PWM,1,1000"), ("ACK", ("PWM", "1", "1000"))),
    (_line("DISARM"), ("ACK", ("DISARM",))),
    (_line("PWM,1,1100"), ("ERR", "NOT_ARMED")),
]


def _check_exchange(host: RawLink) -> None:
    for raw, (kind, what) in EXCHANGE:
        msg = host.reply(raw)
        if kind == "ERR":
            assert isinstance(msg, p.Err) and msg.code == what, (raw, msg)
        elif kind == "ACK":
            assert isinstance(msg, p.Ack) and (msg.command, *msg.detail) == what, (raw, msg)
        else:
            assert isinstance(msg, p.Version), (raw, msg)


def test_the_firmware_answers_every_command_and_error_of_the_protocol(vehicle):
    if MISSING is not None:
        pytest.skip(MISSING)
    with FirmwareRig(vehicle, FirmwareRigOptions(time_scale=10)) as rig:
        host = RawLink(rig.port)
        try:
            _check_exchange(host)
            host.send(_line("PING,7"))
            assert rig.wait_board_s(rig.board_s + 0.05, REPLY_WAIT_S)
            assert host.drain() == []
        finally:
            host.close()


def test_the_virtual_rig_answers_the_same_exchange_as_the_firmware(vehicle):
    with VirtualRig(vehicle, RigOptions(supports_load=False)) as rig:
        host = RawLink(rig.port)
        try:
            _check_exchange(host)
        finally:
            host.close()


def test_the_firmware_raises_a_stream_period_it_cannot_carry_and_holds_it(firmware_rig):
    host = RawLink(firmware_rig.port)
    try:
        host.hello()
        ack = host.reply(_line("STREAM,2"))
        held = int(ack.detail[0])
        line = p.sample_line_max_bytes(4, 8, "", 1023)
        assert held == p.min_stream_period_ms(line, 115200) > 2
        times = []
        while len(times) < 40:
            msg = host.next(skip=(p.Ready, p.Ack))
            if isinstance(msg, p.Sample):
                times.append(msg.t_ms)
        assert np.mean(np.diff(times)) == pytest.approx(held, abs=0.5)
        host.reply(_line("STREAM,0"))
    finally:
        host.close()


def test_a_second_session_needs_no_ready_and_starts_at_once(firmware_rig):
    for _ in range(2):
        opened = firmware_rig.board_s
        with open_slow_client(firmware_rig.port) as c:
            assert c.info.firmware == "thrust-rig-ino" and c.info.fields == ""
        # The board sends READY only before its first HELLO: a client that waited for one
        # would have waited out its whole 10 s handshake timeout here.
        assert firmware_rig.board_s - opened < 1.0


def _motor(m):
    return lambda event: event["motor"] == m


def test_the_watchdog_stops_the_motor_500_ms_after_the_host_goes_quiet_and_latches(
    firmware_rig,
):
    with RawLink(firmware_rig.port) as host:
        trial = watchdog_trial(firmware_rig, host)
    assert WATCHDOG_S - SERVO_FRAME_S <= trial.latency_s <= WATCHDOG_S + SERVO_FRAME_S
    assert trial.after == p.Err("LATCHED", "send ARM first")
    assert trial.rearm == p.Ack("ARM")


def test_each_pwm_command_reaches_the_esc_pin_within_a_frame_and_is_read_back(firmware_rig):
    rig = firmware_rig
    host = RawLink(rig.port)
    step_us, top_us = 80, 1400
    try:
        host.hello()
        host.reply(_line("ARM"))
        host.reply(_line("STREAM,10"))
        for width in range(1000 + step_us, top_us + 1, step_us):
            sent = rig.board_s
            assert host.reply(_line(f"PWM,2,{width}")) == p.Ack("PWM", ("2", str(width)))
            arrived = rig.wait_event("host_line", lambda e: True, after_s=sent)
            pulse = rig.wait_event(
                "pulse",
                lambda e, w=width: e["motor"] == 2 and abs(e["pwm_us"] - w) <= PULSE_JITTER_US,
                after_s=sent,
            )
            # The new width starts at the channel's next pulse, and is seen at its end.
            assert pulse["t_s"] - arrived["t_s"] <= SERVO_FRAME_S + 2 * width * 1e-6 + 0.002
            host.send(_line("PING,1"))
        sample = host.next(skip=(p.Ready, p.Ack))
        assert isinstance(sample, p.Sample)
        assert (sample.motor, sample.pwm_us, sample.armed) == (2, top_us, True)
        host.reply(_line("DISARM"))
    finally:
        host.close()
    assert rig.wait_event("motor_stop", _motor(2), after_s=sent)


def test_a_client_ramp_rises_on_the_pin_to_the_target_and_the_samples_read_it_back(
    firmware_rig,
):
    rig = firmware_rig
    with open_slow_client(rig.port, Limits(slew_us_s=4000)) as client:
        client.stream()
        client.arm()
        started = rig.board_s
        client.ramp_to(3, 1400)
        last = rig.wait_event("pulse", lambda e: e["motor"] == 3 and e["pwm_us"] > 1390, started)
        samples = client.collect(1.0)
        client.ramp_to(3, 1000)
    stopped = rig.wait_event("motor_stop", _motor(3), after_s=last["t_s"])
    widths = [e["pwm_us"] for e in rig.events_of("pulse") if e["motor"] == 3]
    rising = [
        e["pwm_us"]
        for e in rig.events_of("pulse")
        if e["motor"] == 3 and started <= e["t_s"] <= last["t_s"]
    ]
    assert np.all(np.diff(rising) >= -PULSE_JITTER_US), rising
    assert last["pwm_us"] == pytest.approx(1400, abs=PULSE_JITTER_US)
    assert widths[-1] == pytest.approx(1000, abs=PULSE_JITTER_US) and stopped["t_s"] > last["t_s"]
    assert samples and samples[-1].sample.pwm_us == 1400 and samples[-1].sample.motor == 3


# -- bench emulate --firmware + bench calibrate, as subprocesses ----------------------------


def test_emulate_refuses_options_that_only_the_python_rig_has():
    proc = subprocess.run(
        [*BENCH, "emulate", "--firmware", "--fault", "garbage@1"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "--fault" in proc.stderr and "Traceback" not in proc.stderr


def _answer_weight_prompts(calibrate, emulator):
    """Play the hands: for each weight prompt on calibrate's stderr, place the weights in the
    emulator (and wait for it to say so), then press Enter."""
    seen, text = 0, b""
    while chunk := calibrate.stderr.read1(4096):
        text += chunk
        fresh = text[seen:].decode(errors="replace")
        if PROMPT_END not in fresh:
            continue
        seen = len(text)
        asked, grams = weights_asked(fresh)
        if asked:
            emulator.stdin.write(command_for(grams) + "\n")
            emulator.stdin.flush()
            assert json.loads(emulator.stdout.readline()) == {"load_g": grams}
            calibrate.stdin.write(b"\n")
            calibrate.stdin.flush()
    return text.decode(errors="replace")


@needs_toolchain
@pytest.mark.slow
def test_bench_calibrate_against_the_firmware_recovers_the_truth_curves_within_2_percent(
    tmp_path,
):
    emulator = subprocess.Popen(
        [*BENCH, "emulate", "--firmware", "--json", "--time-scale", "10"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        info = json.loads(emulator.stdout.readline())
        assert info["board"] == "mega2560" and set(info["truth_thrust_n"]) == set("1234")
        # The windows are board seconds (calibrate times them by the samples' timestamps),
        # whatever the simulator's speed; only the patience with a silent board is host time.
        calibrate = subprocess.Popen(
            [*BENCH, "calibrate", "--port", info["port"], "--yes", "--json", "--no-plots",
             "--out-dir", str(tmp_path), "--motors", "1,2", "--pwm-step", "100",
             *BoardWindows().cli_options(), "--slew", "8000", *slow_link_options()],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        guard = threading.Timer(CALIBRATE_TIMEOUT_S, calibrate.kill)
        guard.start()
        try:
            log = _answer_weight_prompts(calibrate, emulator)
        finally:
            guard.cancel()
        report = json.loads(calibrate.stdout.read())
        assert calibrate.wait(timeout=60) == 0, log
    finally:
        emulator.send_signal(signal.SIGTERM)
        assert emulator.wait(timeout=30) == 0, emulator.stderr.read()
    assert "Add weights so that 50 g" in log
    # Every averaging window holds the samples of its board seconds, however slowly the
    # simulator ran meanwhile: one sample per stream period, none missing.
    stamps_ms = {}
    for row in read_log(tmp_path / "sweep.csv"):
        if row["phase"] == "avg":
            stamps_ms.setdefault((row["motor"], row["step"]), []).append(int(row["board_time_ms"]))
    period_ms = np.median(np.diff(next(iter(stamps_ms.values()))))
    average_ms = 1000 * BoardWindows().average_s
    for stamps in stamps_ms.values():
        assert stamps[-1] - stamps[0] >= average_ms - 2 * period_ms
        assert np.all(np.diff(stamps) < 2 * period_ms)
    grid = np.array(report["pwm_grid_us"])
    for m in "12":
        got = report["motors"][m]
        lo, hi = got["usable_range_pwm_us"]
        assert lo == 1100 and hi > 1800
        use = (grid >= 1200) & (grid <= min(hi, 1900))
        truth = np.array(info["truth_thrust_n"][m])[use]
        fitted = np.array(got["thrust_n_at_pwm"])[use]
        assert np.max(np.abs(fitted / truth - 1)) <= 0.02, (m, fitted / truth - 1)


def test_the_build_tools_are_reported_when_missing(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    reason = missing_tools()
    assert reason is not None and "apt-get install" in reason and "gcc-avr" in reason

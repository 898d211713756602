"""The virtual rig on a real pty: every injected fault stops the motor within 0.5 s; in
lock-step, the same seed gives the same samples however the host is paced.

The fault tests run the real-time rig. Until a fault the client waits for a loaded machine's
rig with the tests' patience (a late sample then is not the fault under test), from the
fault on with its own sample timeout."""

import pytest
import serial
from waiting import PATIENT_LINK, wait_for

from bench import protocol as p
from bench.board import WATCHDOG_S
from bench.client import SAMPLE_TIMEOUT_S, BenchClient, Limits
from bench.errors import (
    FramingError,
    HandshakeError,
    PortLostError,
    SamplesLateError,
    StuckSensorError,
    TruncatedLineError,
)
from bench.rig import FAULT_KINDS, RigError, RigOptions, VirtualRig
from companion.vehicle import default_truth_path, load_vehicle

STOP_WITHIN_S = 0.5
EXPECTED = {
    "unplug": (PortLostError, "port lost"),
    "garbage": (FramingError, "bad line"),
    "truncated": (TruncatedLineError, "before its checksum"),
    "stuck": (StuckSensorError, "sensor 1 has read"),
    "late": (SamplesLateError, "no sample"),
}


def _stop_latency(rig, kind):
    """The rig's fault-to-stop time in board seconds, once it has seen the stop (None if it
    never did)."""
    wait_for(lambda: rig.stop_latency_s(kind) is not None)
    return rig.stop_latency_s(kind)


def _stopped(rig, motor):
    """True once the rig's motor is at minimum and the board disarmed."""
    return wait_for(lambda: rig.board.pwm_us[motor - 1] == 1000 and not rig.board.armed)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_truth_path())


@pytest.fixture
def running(vehicle):
    rig = VirtualRig(vehicle, RigOptions(time_scale=10)).start()
    client = BenchClient.open(
        rig.port, Limits(slew_us_s=10000), log=lambda text: None, **PATIENT_LINK
    )
    client.stream(2)
    client.arm()
    client.ramp_to(1, 1500)
    client.collect(0.05)
    client.sample_timeout_s = SAMPLE_TIMEOUT_S
    yield rig, client
    client.close()
    rig.stop()


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_injected_fault_stops_the_motor_with_a_clear_message(running, kind):
    rig, client = running
    assert rig.board.pwm_us[0] == 1500
    rig.inject(kind)
    error, words = EXPECTED[kind]
    with pytest.raises(error, match=words):
        client.collect(1.0)
    latency = _stop_latency(rig, kind)
    assert latency is not None and latency <= STOP_WITHIN_S
    assert _stopped(rig, 1)


def test_a_silent_host_is_stopped_by_the_board_watchdog_and_latched(vehicle):
    with VirtualRig(vehicle, RigOptions(time_scale=10)) as rig:
        link = serial.serial_for_url(rig.port, 115200, timeout=0.05)
        framer = p.LineFramer()
        for msg in (p.Hello(), p.Arm(), p.Pwm(2, 1600)):
            link.write(p.encode(msg))
        assert wait_for(lambda: rig.board.pwm_us[1] == 1600)
        assert wait_for(lambda: rig.events_of("watchdog"))
        (wd,) = rig.events_of("watchdog")
        (stop,) = [e for e in rig.events_of("motor_stop") if e["cause"] == "watchdog"]
        # In board time: not before the watchdog time since the last valid line, and the
        # motor stopped by the watchdog's own tick (the exact 500 ms is the pure board's,
        # tests/test_bench_board.py; how late a loaded host serves the tick is not judged).
        assert stop["t_s"] - wd["last_valid_s"] >= WATCHDOG_S
        assert stop["t_s"] == wd["t_s"]
        link.write(p.encode(p.Pwm(2, 1600)))
        replies = []

        def latched():
            replies.extend(p.decode(line) for line in framer.feed(link.read(4096)))
            return any(isinstance(r, p.Err) and r.code == "LATCHED" for r in replies)

        assert wait_for(latched)
        assert p.WatchdogFired(int(wd["t_s"] * 1000)) in replies
        assert rig.board.pwm_us[1] == 1000
        link.close()


def test_scheduled_faults_fire_after_the_first_arm(vehicle):
    opts = RigOptions(time_scale=10, faults=[("garbage", 0.2)])
    with VirtualRig(vehicle, opts) as rig:
        client = BenchClient.open(rig.port, log=lambda text: None, **PATIENT_LINK)
        client.stream(2)
        client.collect(0.4)
        assert not rig.events_of("fault")
        client.arm()
        client.set_pwm(1, 1300)
        with pytest.raises(FramingError):
            client.collect(1.0)
        assert _stop_latency(rig, "garbage") <= STOP_WITHIN_S
        client.close()


def test_unknown_fault_is_refused(vehicle):
    with pytest.raises(RigError, match="unknown fault"):
        VirtualRig(vehicle, RigOptions(faults=[("fire", 1.0)]))


def _stepped_run(vehicle, on_sample=None):
    """Calibration-like traffic against a lock-step rig of seed 1: every sample received."""
    samples = []

    def record(ts):
        samples.append(ts.sample)
        if on_sample is not None:
            on_sample(ts)

    with VirtualRig(vehicle, RigOptions(time_scale=10, lockstep=True)) as rig:
        client = BenchClient.open(
            rig.port, Limits(slew_us_s=10000), log=lambda text: None, window_clock="step"
        )
        client.stream(2)
        client.collect(0.05, record)
        client.arm()
        client.ramp_to(1, 1600, record)
        window = client.collect(0.25, record)
        client.ramp_to(1, 1000, record)
        client.close()
        board_s = rig.now_s()
    return samples, window, board_s


def test_a_lockstep_rig_gives_the_same_samples_however_slowly_the_host_reads(vehicle):
    quick, window, board_s = _stepped_run(vehicle)

    def slow_reader(ts):
        # Host work per sample (what a loaded machine does to the reader): the rig waits
        # for the host instead of running on or dropping samples.
        sum(range(20000))

    slow, _, _ = _stepped_run(vehicle, slow_reader)
    assert slow == quick
    assert len(window) == 0.25 / 0.002  # a window holds exactly its board time's samples
    assert max(ts.sample.adc[0] for ts in window) > min(s.adc[0] for s in quick)
    assert board_s == pytest.approx(quick[-1].t_ms / 1000, abs=0.003)


def test_a_step_needs_a_lockstep_rig_and_a_lockstep_rig_needs_steps(vehicle):
    rig = VirtualRig(vehicle, RigOptions(time_scale=10))
    with rig, pytest.raises(HandshakeError, match="keeps its own time"):
        BenchClient.open(rig.port, log=lambda text: None, window_clock="step")
    rig = VirtualRig(vehicle, RigOptions(time_scale=10, lockstep=True))
    with rig, pytest.raises(HandshakeError, match="pass --window-clock step"):
        BenchClient.open(rig.port, log=lambda text: None)

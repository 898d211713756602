"""Interrupts of a flight: the count and the signal handlers that raise it, what an interrupt
means in each phase (pure), and flights against a scripted PX4-like vehicle on loopback UDP
(the first interrupt lands and disarms, a second asks the vehicle to land, one before
take-off stops, and the signal handlers are the flight's only while it flies)."""

import os
import signal
import sys
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    NOMINAL,
    QUICK_EIGHT,
    FakeVehicle,
    PointMassController,
    fast_config,
    fly_runtime,
)

from companion.link import Link, mavlink
from companion.runtime import EXIT_INTERRUPTED, FlightRuntime
from companion.runtime.interrupts import Interrupts, interrupt_step
from companion.runtime.phase import Disarm, Finish, InterruptLand, Phase, VehicleLand

GROUND_BEFORE_ARMING = [Phase.CONFIGURE, Phase.PREFLIGHT, Phase.PRESTREAM, Phase.OFFBOARD]


@pytest.mark.parametrize("phase", [Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD])
def test_a_first_interrupt_in_the_air_lands_and_disarms(phase):
    assert interrupt_step(phase, 1) == InterruptLand("interrupted", "signal")
    assert interrupt_step(phase, 1).action == "land and disarm"


def test_a_first_interrupt_while_arming_disarms():
    assert interrupt_step(Phase.ARMING, 1) == Disarm()


@pytest.mark.parametrize("phase", GROUND_BEFORE_ARMING)
def test_a_first_interrupt_before_arming_stops(phase):
    assert interrupt_step(phase, 1) == Finish(EXIT_INTERRUPTED, "interrupted before take-off")


@pytest.mark.parametrize("phase", [Phase.LANDING, Phase.DISARMING])
def test_a_first_interrupt_while_the_flight_ends_changes_nothing(phase):
    assert interrupt_step(phase, 1) is None


@pytest.mark.parametrize(
    "phase", [Phase.TAKEOFF, Phase.TRAJECTORY, Phase.HOLD, Phase.LANDING, Phase.DISARMING]
)
def test_a_second_interrupt_with_motors_running_asks_the_vehicle_to_land(phase):
    assert interrupt_step(phase, 2) == VehicleLand("interrupted twice", "second interrupt")
    assert interrupt_step(phase, 3) == VehicleLand("interrupted twice", "second interrupt")


@pytest.mark.parametrize("phase", [*GROUND_BEFORE_ARMING, Phase.ARMING])
def test_two_interrupts_on_the_ground_stop(phase):
    assert interrupt_step(phase, 2) == Finish(EXIT_INTERRUPTED, "interrupted")


def test_interrupts_are_pending_until_taken_and_counted_over_the_flight():
    interrupts = Interrupts()
    assert not interrupts.pending
    interrupts.interrupt()
    assert interrupts.pending
    assert interrupts.take() == 1 and not interrupts.pending
    interrupts.interrupt()
    interrupts.interrupt()
    assert interrupts.take() == 3 and not interrupts.pending


def test_sigint_and_sigterm_count_as_interrupts_inside_signals_only():
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    interrupts = Interrupts()
    with interrupts.signals():
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGTERM)
        assert interrupts.count == 2
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_the_previous_handlers_come_back_when_the_flight_raises():
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(ZeroDivisionError), Interrupts().signals():
        assert signal.getsignal(signal.SIGINT) is not before
        _ = 1 / 0
    assert signal.getsignal(signal.SIGINT) is before


def test_no_handlers_are_installed_unless_asked_or_outside_the_main_thread():
    before = signal.getsignal(signal.SIGINT)
    with Interrupts().signals(install=False):
        assert signal.getsignal(signal.SIGINT) is before
    seen = []

    def in_a_thread():
        with Interrupts().signals():
            seen.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=in_a_thread)
    thread.start()
    thread.join()
    assert seen == [before]


def _runtime(fake):
    link = Link(fake.url)
    rt = FlightRuntime(
        link, NOMINAL, QUICK_EIGHT, lambda v, adaptive: PointMassController(v, adaptive),
        fast_config(),
        err=open(os.devnull, "w"),  # noqa: SIM115 -- the runtime's news, discarded
    )  # fmt: skip
    return link, rt


def _interrupt_when(fake, rt, at_s, times, on_interrupt):
    """From a thread: once the vehicle's clock reaches ``at_s``, interrupt ``times`` times
    (each after the loop handled the one before)."""

    def watch():
        while fake.t_s < at_s and rt.phase.value != "done":
            threading.Event().wait(0.005)
        for _ in range(times):
            on_interrupt()
            while rt.interrupts.pending and rt.phase.value != "done":
                threading.Event().wait(0.005)

    threading.Thread(target=watch, daemon=True).start()


def test_interrupt_in_flight_lands_and_disarms():
    with FakeVehicle() as fake:
        report, rec = fly_runtime(fake, NOMINAL, QUICK_EIGHT, fast_config(), None, 3.5)
    assert report.exit_code == EXIT_INTERRUPTED
    assert report.failsafes[0].kind == "interrupted"
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02
    assert report.trajectory_ticks < QUICK_EIGHT.duration_s * 250 / 2


def test_a_second_interrupt_in_flight_asks_the_vehicle_to_land():
    with FakeVehicle() as fake:
        link, rt = _runtime(fake)
        _interrupt_when(fake, rt, 3.5, 2, rt.interrupts.interrupt)
        report = rt.run(wait_vehicle_s=5.0, handle_signals=False)
        link.close()
        rec = fake.record
    assert [e.kind for e in report.failsafes] == ["interrupted", "interrupted twice"]
    assert rec.command_ids()[-1] == mavlink.MAV_CMD_NAV_LAND
    assert report.outcome == "failsafe: second interrupt"


def test_an_interrupt_before_take_off_stops_without_arming():
    with FakeVehicle() as fake:
        link, rt = _runtime(fake)
        rt.interrupts.interrupt()
        report = rt.run(wait_vehicle_s=5.0, handle_signals=False)
        link.close()
        rec = fake.record
    assert report.exit_code == EXIT_INTERRUPTED
    assert report.outcome == "interrupted before take-off"
    assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM not in rec.command_ids()


def test_sigint_during_the_flight_lands_and_the_previous_handler_comes_back():
    before = signal.getsignal(signal.SIGINT)
    with FakeVehicle() as fake:
        link, rt = _runtime(fake)
        _interrupt_when(fake, rt, 3.5, 1, lambda: os.kill(os.getpid(), signal.SIGINT))
        report = rt.run(wait_vehicle_s=5.0, handle_signals=True)
        link.close()
    assert report.exit_code == EXIT_INTERRUPTED
    assert report.failsafes[0].kind == "interrupted"
    assert signal.getsignal(signal.SIGINT) is before

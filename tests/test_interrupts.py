"""Interrupts of a flight against a scripted PX4-like vehicle on loopback UDP: the first
lands and disarms, a second asks the vehicle to land, one before take-off stops, and the
signal handlers are the flight's only while it flies."""

import os
import signal
import sys
import threading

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

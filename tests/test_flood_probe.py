"""The flood probe: which due control ticks leave their state unanswered, and where it runs."""

import os

os.environ.setdefault("MAVLINK20", "1")

import pytest

from companion.flood_probe import FLOOD_PROBE_EVERY_TICKS, FloodProbe
from companion.link import Link
from companion.runtime import FlightConfig, FlightRuntime, RuntimeConfigError
from companion.signing import LinkSigning
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle


def test_one_due_tick_in_every_n_goes_unanswered():
    probe = FloodProbe(4)
    skipped = [probe.skip() for _ in range(12)]
    assert skipped == [False, False, False, True] * 3
    assert probe.skipped == 3


def test_zero_answers_every_tick():
    probe = FloodProbe(0)
    assert not any(probe.skip() for _ in range(1000))
    assert probe.skipped == 0


@pytest.mark.parametrize("every", [1, -1, -10])
def test_a_probe_that_would_leave_every_state_unanswered_or_is_negative_is_refused(every):
    with pytest.raises(ValueError, match="every_ticks"):
        FloodProbe(every)
    with pytest.raises(RuntimeConfigError, match="flood_probe_every_ticks"):
        FlightConfig(flood_probe_every_ticks=every)


def test_a_fractional_probe_period_is_refused():
    with pytest.raises(RuntimeConfigError, match="flood_probe_every_ticks"):
        FlightConfig(flood_probe_every_ticks=2.5)


@pytest.mark.parametrize(
    ("options", "signed", "probing"),
    [
        ({"output": "motors"}, False, True),
        ({"output": "motors", "lockstep": True}, False, False),  # the vehicle waits for ours
        ({"output": "motors"}, True, False),  # a signed vehicle flies no unsigned frame
        ({"output": "attitude"}, False, False),  # the attitude target is echoed on receipt
        ({"output": "motors", "flood_probe_every_ticks": 0}, False, False),
    ],
)
def test_the_probe_runs_only_on_an_unsigned_real_time_motor_path(options, signed, probing):
    signing = LinkSigning(bytes(range(32))) if signed else None
    link = Link("udpin:127.0.0.1:0", signing=signing)
    try:
        runtime = FlightRuntime(
            link,
            load_vehicle(default_nominal_path()),
            FigureEight(),
            lambda vehicle, adaptive: None,
            FlightConfig(**options),
        )
        expected = FLOOD_PROBE_EVERY_TICKS if probing else 0
        assert runtime.probe.every_ticks == expected
    finally:
        link.close()

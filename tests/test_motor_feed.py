"""companion.runtime.motor_feed: which motor-output report to identify from, and the feed."""

from __future__ import annotations

from companion.link import MotorReport
from companion.runtime.config import FlightConfig
from companion.runtime.motor_feed import MotorOutputFeed, choose_motor_outputs
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
ATTITUDE = FlightConfig(output="attitude")


def test_motor_report_choice_prefers_fast_pwm_then_measured_speeds():
    assert choose_motor_outputs({"ACTUATOR_OUTPUT_STATUS": 250.0, "ESC_STATUS": 250.0}) == (
        "ACTUATOR_OUTPUT_STATUS", "pwm")  # fmt: skip
    assert choose_motor_outputs({"ACTUATOR_OUTPUT_STATUS": 49.9, "ESC_STATUS": 50.0}) == (
        "ACTUATOR_OUTPUT_STATUS", "pwm")  # fmt: skip
    assert choose_motor_outputs({"ACTUATOR_OUTPUT_STATUS": 25.0, "ESC_STATUS": 50.0}) == (
        "ESC_STATUS", "rpm")  # fmt: skip
    assert choose_motor_outputs({"SERVO_OUTPUT_RAW": 50.0}) == ("SERVO_OUTPUT_RAW", "pwm")
    assert choose_motor_outputs({"SERVO_OUTPUT_RAW": 5.0, "ESC_STATUS": 10.0}) is None
    assert choose_motor_outputs({}) is None


def test_a_forced_source_is_the_only_one_chosen_and_needs_the_same_rate():
    both = {"ACTUATOR_OUTPUT_STATUS": 250.0, "ESC_STATUS": 50.0}
    assert choose_motor_outputs(both, "rpm") == ("ESC_STATUS", "rpm")
    assert choose_motor_outputs(both, "pwm") == ("ACTUATOR_OUTPUT_STATUS", "pwm")
    assert choose_motor_outputs({"ACTUATOR_OUTPUT_STATUS": 25.0, "ESC_STATUS": 250.0}, "pwm") == (
        "ACTUATOR_OUTPUT_STATUS", "pwm")  # fmt: skip
    assert (
        choose_motor_outputs({"ACTUATOR_OUTPUT_STATUS": 250.0, "ESC_STATUS": 10.0}, "rpm") is None
    )
    assert choose_motor_outputs({"SERVO_OUTPUT_RAW": 50.0}, "rpm") is None
    assert choose_motor_outputs({"ESC_STATUS": 250.0}, "pwm") is None


def _reports(rate_hz: float, n: int) -> list[MotorReport]:
    return [
        MotorReport("ACTUATOR_OUTPUT_STATUS", "pwm", 1.0 + k / rate_hz, (1500.0,) * 4)
        for k in range(n)
    ]


def test_only_the_adaptive_attitude_path_watches_the_motor_outputs():
    assert MotorOutputFeed(NOMINAL, ATTITUDE, None, print).watching
    assert not MotorOutputFeed(NOMINAL, FlightConfig(output="motors"), None, print).watching
    off = FlightConfig(output="attitude", motor_outputs="off")
    assert not MotorOutputFeed(NOMINAL, off, None, print).watching


def test_fast_outputs_build_the_flight_law_that_identifies_from_them():
    said: list[str] = []
    built: list[str] = []

    def factory(vehicle, kind):
        built.append(kind)
        return object()

    feed = MotorOutputFeed(NOMINAL, ATTITUDE, factory, said.append)
    feed.take(_reports(250.0, 50), [], counting=True)
    assert feed.decide() is not None
    assert built == ["pwm"] and feed.kind == "pwm" and not feed.watching
    assert feed.info["used"] and abs(feed.info["rate_hz"] - 250.0) < 1e-6
    assert said == ["motor outputs: ACTUATOR_OUTPUT_STATUS at 250 Hz (pwm); identifying mass and "
                    "inertia from them"]  # fmt: skip


def test_slow_outputs_are_said_once_and_leave_the_mass_only():
    said: list[str] = []
    feed = MotorOutputFeed(NOMINAL, ATTITUDE, lambda v, k: object(), said.append)
    feed.take(_reports(5.0, 10), [], counting=True)
    assert feed.decide() is None and feed.kind is None
    assert said == ["motor outputs not used: none at 20 Hz or more (ACTUATOR_OUTPUT_STATUS at "
                    "5 Hz); identifying the mass only"]  # fmt: skip


def test_reports_outside_the_count_are_not_counted():
    feed = MotorOutputFeed(NOMINAL, ATTITUDE, lambda v, k: object(), print)
    feed.take(_reports(250.0, 50), [], counting=False)
    assert feed.decide() is None

"""companion.runtime.handshake: the message intervals a flight asks for."""

from __future__ import annotations

from companion.esc_status import ESC_STATUS_ID
from companion.link import ARDUPILOT_PROFILE, PX4_PROFILE, mavlink
from companion.runtime.config import FlightConfig
from companion.runtime.handshake import (
    HEARTBEAT_HZ,
    IntervalRequest,
    message_intervals,
    motor_report_messages,
)


def test_the_motor_path_asks_for_telemetry_and_its_echoes_at_the_control_rate_then_status():
    config = FlightConfig(output="motors", rate_hz=250.0, slow_telemetry_hz=2.0)
    got = message_intervals(config, PX4_PROFILE, motor_outputs=False)
    assert [(r.name, r.rate_hz, r.essential) for r in got] == [
        ("ATTITUDE", 250.0, True),
        ("LOCAL_POSITION_NED", 250.0, True),
        ("EXTENDED_SYS_STATE", 2.0, False),
        ("SYS_STATUS", 2.0, False),
        ("ACTUATOR_OUTPUT_STATUS", 250.0, False),
        ("ATTITUDE_TARGET", 250.0, False),
        ("HEARTBEAT", HEARTBEAT_HZ, False),
    ]


def test_the_attitude_path_asks_for_its_echo_and_the_stacks_motor_reports():
    config = FlightConfig(output="attitude", rate_hz=100.0, motor_output_rate_hz=200.0)
    got = message_intervals(config, ARDUPILOT_PROFILE, motor_outputs=True)
    assert got[4] == IntervalRequest(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 100.0, False)
    assert got[6:] == [IntervalRequest(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 200.0, False)]


def test_a_forced_motor_output_source_asks_only_for_its_reports():
    ids = {
        source: [r.message_id for r in message_intervals(
            FlightConfig(output="attitude", motor_outputs=source), PX4_PROFILE, motor_outputs=True
        )[6:]]
        for source in ("auto", "pwm", "rpm")
    }  # fmt: skip
    assert ids == {
        "auto": [mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, ESC_STATUS_ID],
        "pwm": [mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS],
        "rpm": [ESC_STATUS_ID],
    }
    # ArduPilot has no ESC_STATUS: rpm asks for nothing (the flight says so once)
    assert motor_report_messages("rpm", ARDUPILOT_PROFILE) == ()
    assert motor_report_messages("pwm", ARDUPILOT_PROFILE) == (
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    )


def test_a_message_the_dialect_does_not_know_is_named_by_its_id():
    assert IntervalRequest(59_999, 1.0, False).name == "59999"

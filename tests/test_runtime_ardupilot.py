"""The flight state machine against a scripted ArduCopter-like vehicle on loopback UDP."""

import io
import os
import sys

os.environ.setdefault("MAVLINK20", "1")

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    COPTER_GUIDED,
    COPTER_LAND,
    ArduCopterFake,
    PointMassController,
    Script,
    fly_runtime,
)

from companion.link import mavlink
from companion.runtime import EXIT_ABORTED, EXIT_INTERRUPTED, EXIT_OK, FlightConfig
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
SHORT_EIGHT = FigureEight(size_m=0.6, period_s=1.5, altitude_m=0.5, ramp_s=0.3)
FAST = {
    "takeoff_min_s": 1.0,
    "settle_s": 0.2,
    "descent_speed_m_s": 1.0,
    "brake_s": 0.3,
    "hold_s": 0.5,
}
CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def _fly(script=None, output="attitude", interrupt_at_s=None, **cfg):
    options = {**FAST, "output": output, "lockstep": True, **cfg}
    with ArduCopterFake(script) as fake:
        return fly_runtime(
            fake, NOMINAL, SHORT_EIGHT, FlightConfig(**options), None, interrupt_at_s
        )


def test_ardupilot_vehicle_is_asked_for_guided_not_offboard():
    # ArduCopter spools the motors up (MOT_SPOOL_TIME) before a positive thrust lifts it.
    report, rec = _fly(Script(spool_up_s=0.5))
    assert report.exit_code == EXIT_OK, report.outcome
    assert report.extra["autopilot"] == "ardupilot"
    assert rec.mode_requests() == [(CUSTOM, float(COPTER_GUIDED))]
    assert rec.modes == [COPTER_GUIDED]  # never RTL (6, PX4's OFFBOARD number) nor LAND
    ids = rec.command_ids()
    assert ids.index(mavlink.MAV_CMD_DO_SET_MODE) < ids.index(ARM)
    # SET_ATTITUDE_TARGET's positive thrust takes off by itself: no NAV_TAKEOFF.
    assert mavlink.MAV_CMD_NAV_TAKEOFF not in ids
    assert rec.motor_setpoints == 0 and rec.attitude_setpoints > 500
    assert rec.max_altitude_m == pytest.approx(0.5, abs=0.05)
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02
    assert report.rms_position_error_m < 0.05


def test_ardupilot_refuses_motor_output_before_arming():
    report, rec = _fly(output="motors")
    assert report.exit_code == EXIT_ABORTED
    assert [e.kind for e in report.failsafes] == ["unsupported output"]
    assert "--output attitude" in report.outcome
    assert rec.commands == [] and rec.param_requests == []
    assert rec.armed_at_s is None and rec.motor_setpoints == 0


def test_ardupilot_refuses_attitude_output_when_guid_options_bit3_clear():
    report, rec = _fly(Script(params={"GUID_OPTIONS": 1.0}))  # only AllowArmingFromTX
    assert report.exit_code == EXIT_ABORTED
    assert report.phase_reached == "preflight"
    assert [e.kind for e in report.failsafes] == ["preflight refused"]
    assert "GUID_OPTIONS is 1" in report.outcome and "set GUID_OPTIONS = 9" in report.outcome
    assert rec.param_requests == [("GUID_OPTIONS", -1)]
    assert ARM not in rec.command_ids() and mavlink.MAV_CMD_DO_SET_MODE not in rec.command_ids()
    assert rec.armed_at_s is None


def test_ardupilot_refuses_attitude_output_when_guid_options_is_unanswered():
    report, rec = _fly(Script(answer_params=False), command_timeout_wall_s=0.1, command_retries=1)
    assert report.exit_code == EXIT_ABORTED
    assert "no answer to PARAM_REQUEST_READ GUID_OPTIONS in 0.2 s" in report.outcome
    assert rec.param_requests == [("GUID_OPTIONS", -1)] * 2
    assert ARM not in rec.command_ids() and rec.armed_at_s is None


def test_ardupilot_angle_boost_on_is_a_warning_not_a_refusal():
    report, rec = _fly(Script(params={"ATC_ANGLE_BOOST": 1.0}), interrupt_at_s=0.2)
    assert report.exit_code == EXIT_INTERRUPTED, report.outcome
    assert report.failsafes == []
    assert len(report.extra["warnings"]) == 1
    assert "set ATC_ANGLE_BOOST = 0" in report.extra["warnings"][0]
    # The pre-flight checks passed: the message intervals were set after them.
    assert [name for name, _ in rec.param_requests] == ["GUID_OPTIONS", "ATC_ANGLE_BOOST"]
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE in rec.message_intervals


def test_ardupilot_leaving_guided_while_flying_is_a_failsafe():
    report, rec = _fly(Script(leave_guided_at_s=1.5))
    assert report.exit_code == EXIT_ABORTED
    assert [e.kind for e in report.failsafes] == ["guided lost"]
    assert report.outcome == "vehicle left guided"
    assert report.failsafes[0].action == "stop (vehicle in charge)"
    # The vehicle is in charge: the companion neither lands nor disarms it.
    assert rec.command_ids()[-1] == ARM and rec.disarmed_at_s is None
    assert rec.modes == [COPTER_GUIDED, mavlink.COPTER_MODE_LOITER]
    assert rec.max_altitude_m > 0.05


def test_ardupilot_stale_telemetry_in_flight_asks_for_land_mode():
    report, rec = _fly(Script(telemetry_stops_at_s=1.5), stale_timeout_wall_s=0.3)
    assert report.exit_code == EXIT_ABORTED
    assert [e.kind for e in report.failsafes] == ["stale telemetry"]
    assert report.failsafes[0].action == "vehicle asked to land (LAND mode)"
    assert rec.mode_requests()[-1] == (CUSTOM, float(COPTER_LAND))
    assert rec.modes[-1] == COPTER_LAND
    assert mavlink.MAV_CMD_NAV_LAND not in rec.command_ids()


class _ObservingController(PointMassController):
    """The point-mass law that records the periods the runtime feeds it."""

    def __init__(self, vehicle, kind: str) -> None:
        super().__init__(vehicle, True)
        self.kind = kind
        self.observed: list[tuple[float, float]] = []

    def observe(self, state, torque, thrust_n, omega, rotation_known=True) -> bool:
        self.observed.append((state.t_s, thrust_n))
        return False


def test_ardupilot_servo_outputs_feed_the_identifier_paired_with_the_states():
    made: list[_ObservingController] = []

    def applied(vehicle, kind):
        made.append(_ObservingController(vehicle, kind))
        return made[-1]

    pwm = (1450, 1500, 1550, 1600)
    with ArduCopterFake(Script(servo_output_hz=50.0, servo_output_pwm_us=pwm)) as fake:
        report, rec = fly_runtime(
            fake, NOMINAL, SHORT_EIGHT, FlightConfig(**FAST, output="attitude", lockstep=True),
            applied_factory=applied,
        )  # fmt: skip
    assert report.exit_code == EXIT_OK, report.outcome
    # asked for SERVO_OUTPUT_RAW (ArduPilot's report of its outputs) at 250 Hz
    assert rec.message_intervals[mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW] == 4000.0
    info = report.extra["motor_outputs"]
    assert info["used"] and info["kind"] == "pwm" and info["message"] == "SERVO_OUTPUT_RAW"
    assert info["rate_hz"] == pytest.approx(50.0, rel=0.05)
    (law,) = made
    # only the first periods, before the first report, are not paired
    assert len(law.observed) > 300 and info["dropped"] <= 5
    times = [t for t, _ in law.observed]
    assert times == sorted(set(times))
    expected = sum(
        float(m.curve.thrust_at_pwm_n(p)) for m, p in zip(NOMINAL.motors, pwm, strict=True)
    )
    assert law.observed[-1][1] == pytest.approx(expected, rel=1e-9)


def test_servo_outputs_that_stop_in_flight_are_said_once_and_the_flight_goes_on():
    made: list[_ObservingController] = []

    def applied(vehicle, kind):
        made.append(_ObservingController(vehicle, kind))
        return made[-1]

    news = io.StringIO()
    stop_s = 2.0
    with ArduCopterFake(Script(servo_output_hz=50.0, servo_output_stops_at_s=stop_s)) as fake:
        report, _ = fly_runtime(
            fake, NOMINAL, SHORT_EIGHT, FlightConfig(**FAST, output="attitude", lockstep=True),
            applied_factory=applied, err=news,
        )  # fmt: skip
    assert report.exit_code == EXIT_OK, report.outcome
    said = [line for line in news.getvalue().splitlines() if "motor outputs stopped" in line]
    assert len(said) == 1, news.getvalue()
    (law,) = made
    # the identifier was fed up to the last report only
    assert law.observed and max(t for t, _ in law.observed) <= stop_s
    assert report.extra["motor_outputs"]["used"]


@pytest.mark.parametrize("hz", [0.0, 5.0])
def test_ardupilot_without_fast_servo_outputs_identifies_the_mass_only(hz):
    made = []
    with ArduCopterFake(Script(servo_output_hz=hz)) as fake:
        report, _ = fly_runtime(
            fake, NOMINAL, SHORT_EIGHT, FlightConfig(**FAST, output="attitude", lockstep=True),
            applied_factory=lambda v, kind: made.append(kind),
        )  # fmt: skip
    assert report.exit_code == EXIT_OK, report.outcome
    assert report.extra["motor_outputs"]["used"] is False
    assert made == []


def test_ardupilot_asked_for_rotor_speeds_says_it_has_none_once_and_identifies_the_mass_only():
    # ArduPilot reports its ESCs' speeds in ESC_TELEMETRY_1_TO_4, without a timestamp to pair
    # them with the states (docs/sitl.md): with --motor-outputs rpm nothing is asked for, the
    # SERVO_OUTPUT_RAW that comes is not used, and the flight says so once
    made, news = [], io.StringIO()
    with ArduCopterFake(Script(servo_output_hz=50.0)) as fake:
        config = FlightConfig(**FAST, output="attitude", lockstep=True, motor_outputs="rpm")
        report, rec = fly_runtime(
            fake, NOMINAL, SHORT_EIGHT, config, err=news,
            applied_factory=lambda v, kind: made.append(kind),
        )  # fmt: skip
    assert report.exit_code == EXIT_OK, report.outcome
    assert mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW not in rec.message_intervals
    info = report.extra["motor_outputs"]
    assert info["source"] == "rpm" and info["used"] is False and made == []
    assert info["rates_hz"]["SERVO_OUTPUT_RAW"] == pytest.approx(50.0, rel=0.05)
    said = [line for line in news.getvalue().splitlines() if "motor outputs" in line]
    assert said == [
        "companion: motor outputs not used: no rpm at 20 Hz or more (SERVO_OUTPUT_RAW at "
        "50 Hz); identifying the mass only"
    ]

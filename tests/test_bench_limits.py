"""The per-sample checks of a bench run: current and thrust limits, a stuck force sensor."""

from bench import protocol as p
from bench.board_info import BoardInfo
from bench.errors import LimitError, StuckSensorError
from bench.limits import Limits, SampleMonitor

INFO = BoardInfo(1, "test", motors=2, sensors_per_motor=2, r_m_ohm=0, adc_max=1023, fields="")


def _sample(adc=(500, 600, 0, 0), pwm_us=1500, motor=1, current_ma=None, armed=True):
    return p.Sample(0, motor, pwm_us, adc, current_ma=current_ma, armed=armed)


def test_current_above_the_limit_is_a_limit_error_even_before_the_handshake():
    monitor = SampleMonitor(Limits(max_current_a=10.0), stuck_window_s=0.2)
    assert monitor.check(_sample(current_ma=9_000), 0.0, None, None) is None
    err = monitor.check(_sample(current_ma=12_500), 0.0, None, None)
    assert isinstance(err, LimitError) and "12.50 A above 10.0 A" in str(err)


def test_thrust_above_the_limit_is_a_limit_error_while_the_motor_runs():
    monitor = SampleMonitor(Limits(max_thrust_n=5.0), stuck_window_s=0.2)
    assert monitor.check(_sample(), 0.0, INFO, lambda s: 4.0) is None
    err = monitor.check(_sample(), 0.0, INFO, lambda s: 6.0)
    assert isinstance(err, LimitError) and "6.00 N above 5.0 N" in str(err)
    # the motor at its minimum: no thrust check
    assert monitor.check(_sample(pwm_us=1000), 0.0, INFO, lambda s: 6.0) is None


def test_a_sensor_under_the_running_motor_that_does_not_change_is_stuck_after_the_window():
    monitor = SampleMonitor(Limits(), stuck_window_s=0.2)
    assert monitor.check(_sample(adc=(500, 600, 0, 0)), 0.0, INFO, None) is None
    assert monitor.check(_sample(adc=(501, 600, 0, 0)), 0.1, INFO, None) is None
    err = monitor.check(_sample(adc=(502, 600, 0, 0)), 0.25, INFO, None)
    assert isinstance(err, StuckSensorError) and err.args[0].startswith("sensor 2 has read 600")


def test_a_stopped_motor_forgets_what_the_sensors_read():
    monitor = SampleMonitor(Limits(), stuck_window_s=0.2)
    monitor.check(_sample(), 0.0, INFO, None)
    assert monitor.check(_sample(armed=False), 0.1, INFO, None) is None
    # the window starts again after the stop: 0.15 s of the same counts is not stuck
    assert monitor.check(_sample(), 0.15, INFO, None) is None
    assert monitor.check(_sample(), 0.3, INFO, None) is None
    assert isinstance(monitor.check(_sample(), 0.4, INFO, None), StuckSensorError)


def test_two_equal_counts_either_side_of_a_gap_in_the_stream_are_not_a_stuck_sensor():
    # A rig that sent nothing for 0.8 s (a busy machine): the counts around the gap match
    # by chance; the samples after it must show the window again.
    monitor = SampleMonitor(Limits(), stuck_window_s=0.2)
    assert monitor.check(_sample(adc=(730, 600, 0, 0)), 0.0, INFO, None) is None
    assert monitor.check(_sample(adc=(730, 601, 0, 0)), 0.8, INFO, None) is None
    assert monitor.check(_sample(adc=(730, 602, 0, 0)), 0.9, INFO, None) is None
    err = monitor.check(_sample(adc=(730, 603, 0, 0)), 1.05, INFO, None)
    assert isinstance(err, StuckSensorError) and "730 counts for 0.25 s" in str(err)


def test_a_stuck_sensor_needs_more_than_two_samples_over_the_window():
    monitor = SampleMonitor(Limits(), stuck_window_s=0.2)
    assert monitor.check(_sample(), 0.0, INFO, None) is None
    assert monitor.check(_sample(), 0.2, INFO, None) is None
    assert isinstance(monitor.check(_sample(), 0.21, INFO, None), StuckSensorError)

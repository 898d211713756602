"""The follow monitor: the vehicle's echoes judged against the setpoints sent."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.follow_monitor import FOLLOW_HISTORY, FollowMonitor, quat_angle_rad

LEVEL = [1.0, 0.0, 0.0, 0.0]
OURS = [0.5] * 4
FOREIGN = [0.7, 0.3, 0.3, 0.7]
"""A third party's motor flood: 0.2 from ours, beyond the 0.15 of a near echo."""


def _varying(k: int) -> list[float]:
    """As far from ours as FOREIGN but never the same twice, as a level hold's outputs."""
    return [0.7 + 0.001 * k, 0.3, 0.3, 0.7]


PERIOD_S = 0.004


def _proven(monitor: FollowMonitor, stamp_s: float = 1.0, commands: list[float] = OURS) -> None:
    """``commands`` sent answering the state of ``stamp_s`` and echoed a period later."""
    monitor.sent_motors(commands, stamp_s)
    assert monitor.reported_motors(commands, stamp_s + PERIOD_S).ok


def test_an_exact_echo_is_ours_and_a_near_one_is_not_judged():
    monitor = FollowMonitor()
    _proven(monitor)
    for k in range(5):  # within 0.15 of a command: an inexact output mapping, or a level hold
        assert monitor.reported_motors([0.6] * 4, 1.004 + PERIOD_S * k).ok
    assert monitor.foreign == 0


def test_one_foreign_echo_while_the_vehicle_cannot_be_holding_is_the_verdict():
    monitor = FollowMonitor()
    _proven(monitor, 1.000)
    _proven(monitor, 1.004, [0.51] * 4)
    # a flood flown once between ours: the vehicle received 0.51 no earlier than the echo of
    # 1.004 (it flew 0.50 then), so 12 ms later it cannot be holding on its own
    verdict = monitor.reported_motors(FOREIGN, 1.016)
    assert not verdict.ok and "motor outputs 0.21" in verdict.reason
    assert monitor.foreign == 1


def test_far_echoes_each_after_a_late_setpoint_are_no_verdict():
    monitor = FollowMonitor()
    for k in range(3):
        t = 1.0 + 0.1 * k
        _proven(monitor, t, [0.5 + 0.01 * k] * 4)
        # more than MOTOR_HOLD_AFTER_S after the proven receipt, each other's value (not one
        # setpoint repeated): the vehicle's own hold after a late command
        assert monitor.reported_motors(_varying(k), t + 0.03).ok
    assert monitor.foreign == 0


def test_after_a_late_setpoint_foreign_looking_echoes_are_the_vehicles_own_hold():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    # more than MOTOR_HOLD_AFTER_S after the state the proven command answered: the vehicle
    # may have expired it and hold level on its own
    for k in range(5):
        assert monitor.reported_motors(_varying(k), 1.021 + PERIOD_S * k).ok
    assert monitor.foreign == 0


def test_a_foreign_setpoint_passed_through_is_foreign_even_when_the_vehicle_may_hold():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    # long after the proven command: repeated float for float, it is no level hold
    assert monitor.reported_motors(FOREIGN, 1.1).ok
    verdict = monitor.reported_motors(FOREIGN, 1.104)
    assert not verdict.ok and "motor outputs 0.20" in verdict.reason


def test_a_flood_flown_alone_after_our_own_level_hold_is_passed_through():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    monitor.forget()  # the companion held level (stale telemetry), then resumed its commands
    monitor.sent_motors(OURS, 1.2)
    # the vehicle flies only the flood: no echo of ours comes back, the flood repeats
    assert monitor.reported_motors(FOREIGN, 1.204).ok
    verdict = monitor.reported_motors(FOREIGN, 1.208)
    assert not verdict.ok and "motor outputs 0.20" in verdict.reason
    # one of our commands from before the forget, flown late over two cycles: ours
    late = FollowMonitor()
    _proven(late, 1.0, FOREIGN)
    late.forget()
    late.sent_motors(OURS, 1.2)
    assert all(late.reported_motors(FOREIGN, 1.204 + PERIOD_S * k).ok for k in range(3))
    # before the vehicle ever flew a command of ours, the same says nothing
    fresh = FollowMonitor()
    fresh.sent_motors(OURS, 1.2)
    assert all(fresh.reported_motors(FOREIGN, 1.204 + PERIOD_S * k).ok for k in range(3))


def test_a_level_hold_far_from_our_commands_is_not_foreign():
    monitor = FollowMonitor()
    _proven(monitor, 1.0, [0.65] * 4)  # the companion asks for much more than hover
    for k in range(5):  # the vehicle's own hold near hover, 0.4 below our commands
        hold = [0.28 + 0.001 * k, 0.22, 0.25, 0.26]
        assert monitor.reported_motors(hold, 1.1 + PERIOD_S * k).ok
    for k in range(5):  # saturated or idle: a hold may repeat at a limit
        assert monitor.reported_motors([1.0, 0.0, 0.2, 0.9], 1.2 + PERIOD_S * k).ok
        assert monitor.reported_motors([0.0] * 4, 1.3 + PERIOD_S * k).ok
    assert monitor.foreign == 0


def _stale_ours_then(monitor: FollowMonitor, echoes, whole_us: bool = False) -> list[bool]:
    """Ours (0.5, 0.51, 0.52... each answering a state of 1.0 s: a stalling vehicle flies them
    late, so no echo proves a recent receipt) echoed at the ``None`` entries of ``echoes``
    (time, outputs or None); the verdicts' ``ok``."""
    oks = []
    for k, (t_s, outputs) in enumerate(echoes):
        if outputs is None:
            outputs = [0.5 + 0.01 * k] * 4
            monitor.sent_motors(outputs, 1.0)
        oks.append(monitor.reported_motors(outputs, t_s, whole_us).ok)
    return oks


def test_a_flood_flown_in_single_cycles_between_ours_is_foreign_without_a_recent_proof():
    monitor = FollowMonitor()
    # each flood cycle more than MOTOR_HOLD_AFTER_S after anything proving a receipt
    echoes = [(1.004, None), (1.040, FOREIGN), (1.044, None), (1.072, FOREIGN)]
    assert _stale_ours_then(monitor, echoes) == [True, True, True, False]
    assert monitor.foreign == 2
    # the same flood cycles with outputs that differ: a hold's, not judged
    varying = FollowMonitor()
    echoes = [(1.004, None), (1.040, _varying(1)), (1.044, None), (1.072, _varying(2))]
    assert all(_stale_ours_then(varying, echoes)) and varying.foreign == 0


def test_repeated_far_outputs_need_a_cycle_of_ours_between_them_and_the_window():
    monitor = FollowMonitor()
    # the vehicle's own hold repeating one output, nothing of ours flown in between
    echoes = [(1.004, None), (1.040, FOREIGN), (1.048, _varying(1)), (1.056, FOREIGN)]
    assert all(_stale_ours_then(monitor, echoes)) and monitor.foreign == 0
    apart = FollowMonitor()  # a cycle of ours between them, but further apart than 0.25 s
    echoes = [(1.004, None), (1.040, FOREIGN), (1.044, None), (1.296, FOREIGN)]
    assert all(_stale_ours_then(apart, echoes)) and apart.foreign == 0


def test_a_flood_flown_now_and_then_is_paired_over_a_quarter_second():
    # a flood locked near the phase where ours replaces it: flown 150 ms apart, ours between
    monitor = FollowMonitor()
    echoes = [(1.004, None), (1.040, FOREIGN), (1.044, None), (1.120, None), (1.190, FOREIGN)]
    assert _stale_ours_then(monitor, echoes) == [True, True, True, True, False]
    assert monitor.foreign == 2


def test_a_link_that_reports_whole_microseconds_proves_nothing_by_repetition():
    # ours came back rounded to whole microseconds: a steady hold's outputs may repeat
    monitor = FollowMonitor()
    echoes = [(1.004, None), (1.040, FOREIGN), (1.044, None), (1.072, FOREIGN)]
    assert all(_stale_ours_then(monitor, echoes, whole_us=True))
    assert monitor.reported_motors(FOREIGN, 1.076).ok  # two cycles in a row: no proof either
    assert monitor.foreign == 0


def test_echoes_before_any_exact_match_are_not_judged():
    monitor = FollowMonitor()
    monitor.sent_motors(OURS, 1.0)
    for k in range(5):  # what the vehicle flew before the companion's commands arrived
        assert monitor.reported_motors(FOREIGN, 1.0 + PERIOD_S * k).ok
    assert monitor.foreign == 0


def test_a_command_sent_twice_is_proven_by_its_oldest_stamp():
    monitor = FollowMonitor()
    monitor.sent_motors(OURS, 1.0)
    monitor.sent_motors(OURS, 1.015)
    assert monitor.reported_motors(OURS, 1.016).ok  # which of the two: the older, to be safe
    for k in range(3):
        assert monitor.reported_motors(_varying(k), 1.021 + PERIOD_S * k).ok


def test_a_history_that_lost_the_proven_command_judges_nothing():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    for k in range(FOLLOW_HISTORY):  # a burst of sends before the next echo is read
        monitor.sent_motors([0.4] * 4, 1.0 + 1e-4 * (k + 1))
    for _ in range(3):
        assert monitor.reported_motors(FOREIGN, 1.008).ok


def test_outputs_off_fail_at_once_while_the_vehicle_flies_ours_only():
    monitor = FollowMonitor()
    monitor.sent_motors([0.2] * 4, 1.0)
    assert monitor.reported_motors([0.0] * 4, 1.0).ok  # the echo of before the arming
    assert monitor.reported_motors([0.2] * 4, 1.004).ok
    verdict = monitor.reported_motors([0.0] * 4, 1.008)
    assert not verdict.ok and verdict.reason.startswith("motor outputs off")
    late = FollowMonitor()
    _proven(late, 1.0)
    assert late.reported_motors([0.0] * 4, 1.05).ok  # late: the vehicle's own hold may idle


def test_a_late_command_is_live_from_the_cycle_it_first_appeared_in():
    monitor = FollowMonitor()
    monitor.sent_motors([0.4] * 4, 0.99)
    monitor.sent_motors(OURS, 1.0)
    # the round trip took 30 ms, more than MOTOR_HOLD_AFTER_S after the state it answers,
    # but the cycle before showed the previous command: OURS arrived after 1.028
    assert monitor.reported_motors([0.4] * 4, 1.028).ok
    assert monitor.reported_motors(OURS, 1.032).ok
    assert not monitor.reported_motors(FOREIGN, 1.036).ok
    # without the cycle before, the same late round trip proves nothing recent
    unproven = FollowMonitor()
    unproven.sent_motors(OURS, 1.0)
    assert unproven.reported_motors(OURS, 1.032).ok
    assert unproven.reported_motors(_varying(0), 1.036).ok


def test_an_echo_out_of_order_is_not_judged():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    assert not monitor.reported_motors(FOREIGN, 1.008).ok
    assert monitor.reported_motors(FOREIGN, 1.006).ok  # older than the last: skipped
    assert monitor.foreign == 1


def test_outputs_of_a_disarmed_vehicle_fail_however_late():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    verdict = monitor.reported_motors([-1.0] * 4, 2.0)  # pwm 0: disarmed
    assert not verdict.ok and verdict.reason.startswith("motor outputs off")


def test_an_inverted_attitude_target_does_not_follow_and_forget_clears_the_history():
    monitor = FollowMonitor()
    monitor.sent_attitude(LEVEL, 0.4, 1.0)
    assert monitor.reported_attitude(LEVEL, 0.4, 1.004).ok
    assert monitor.reported_attitude([0.999, 0.04, 0.0, 0.0], 0.45, 1.008).ok  # near
    inverted = [0.0, 1.0, 0.0, 0.0]
    verdict = monitor.reported_attitude(inverted, 0.4, 1.012)
    assert not verdict.ok and "ATTITUDE_TARGET 3.14 rad" in verdict.reason
    monitor.forget()
    assert monitor.reported_attitude(inverted, 0.4, 1.02).ok  # nothing sent: nothing to judge


def test_a_saturated_mixers_thrust_either_way_of_the_setpoints_is_ours_with_its_attitude():
    # companion demo --duration 2.5 --size 1 --period 2 on the attitude path: the vehicle
    # echoed the setpoint's quaternion exactly while its mixer, clipped at idle, achieved
    # 0.07 more thrust than sent; that was judged someone else's setpoint
    monitor = FollowMonitor()
    tilted = [0.995, 0.0, 0.0998, 0.0]
    monitor.sent_attitude(tilted, 0.48, 1.0)
    for i, thrust in enumerate((0.55, 0.41, 0.55, 0.41)):
        assert monitor.reported_attitude(tilted, thrust, 1.004 + 0.004 * i).ok
    assert monitor.exact == 4
    # the same thrust with an attitude not exactly sent is still not ours
    other = [0.999, 0.04, 0.0, 0.0]
    verdicts = [monitor.reported_attitude(other, 0.55, t) for t in (1.02, 1.024, 1.028)]
    assert not verdicts[-1].ok and "thrust 0.07" in verdicts[-1].reason


@given(
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: sum(v * v for v in q) > 0.01
    )
)
def test_a_quaternion_and_its_negative_are_the_same_attitude(q):
    assert quat_angle_rad(q, [-v for v in q]) == pytest.approx(0.0, abs=1e-6)


TILTED = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]
"""A third party's attitude setpoint: 34 deg of roll."""


def test_a_tilted_attitude_target_on_the_motor_path_is_foreign_without_a_recent_proof():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    # far later than MOTOR_HOLD_AFTER_S: the motor outputs could be the vehicle's own level
    # hold, but a level hold targets level; a tilted target is someone else's setpoint
    verdict = monitor.reported_target(TILTED, 1.2)
    assert not verdict.ok and "ATTITUDE_TARGET tilted 34 deg" in verdict.reason
    assert monitor.foreign == 1


def test_a_tilted_target_stamped_before_the_newest_proven_command_is_still_foreign():
    monitor = FollowMonitor()
    for k in range(3):  # the vehicle flies ours cycle after cycle
        _proven(monitor, 1.0 + PERIOD_S * k, [0.5 + 0.01 * k] * 4)
    # a flood's setpoint taken at 1.006 (after the cycle of 1.004 flew ours), replaced by our
    # next command before a cycle flew it: the vehicle reports it stamped when it arrived,
    # and it is judged after the echoes that proved ours of 1.008
    assert monitor.reported_target(TILTED, 1.004).ok  # no later than the first that flew ours
    verdict = monitor.reported_target(TILTED, 1.006)
    assert not verdict.ok and "ATTITUDE_TARGET tilted 34 deg" in verdict.reason


def test_level_attitude_targets_on_the_motor_path_are_the_vehicles_own_hold():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    yawed = [math.cos(1.0), 0.0, 0.0, math.sin(1.0)]  # level at any heading
    for k in range(10):
        assert monitor.reported_target(yawed if k % 2 else LEVEL, 1.1 + PERIOD_S * k).ok
    assert monitor.foreign == 0


def test_motor_path_targets_before_our_commands_were_flown_are_not_judged():
    monitor = FollowMonitor()
    monitor.sent_motors(OURS, 1.0)
    for k in range(3):  # no exact echo yet: the vehicle may still fly its take-off
        assert monitor.reported_target(TILTED, 1.0 + PERIOD_S * k).ok
    _proven(monitor, 1.1, [0.45] * 4)
    # stamped no later than the proven command's state: an old target (PX4 resends its last
    # attitude setpoint with its old time after 0.5 s without a new one)
    assert monitor.reported_target(TILTED, 1.05).ok
    assert monitor.reported_target(TILTED, 1.1).ok
    monitor.forget()  # the companion's own level hold: the motor history is gone
    assert monitor.reported_target(TILTED, 1.2).ok
    assert monitor.reported_target(TILTED, 1.204).ok
    assert monitor.foreign == 0


def test_motor_outputs_read_after_a_newer_target_are_still_judged():
    monitor = FollowMonitor()
    _proven(monitor, 1.0)
    assert monitor.reported_target(LEVEL, 1.012).ok
    # the motor outputs of an earlier cycle, read after the target: their own stream's order
    verdict = monitor.reported_motors(FOREIGN, 1.008)
    assert not verdict.ok and "motor outputs 0.20" in verdict.reason


def test_the_motor_outputs_a_vehicle_echoes_name_the_newest_command_sent_and_its_stamp():
    monitor = FollowMonitor()
    monitor.sent_motors(OURS, 0.1)
    monitor.sent_motors(FOREIGN, 0.2)
    monitor.sent_motors(OURS, 0.3)
    # an echo in whole-ish microseconds: 1 us off is still the command, and the newest of
    # equal ones is named
    assert monitor.sent_stamp([c + 0.001 for c in OURS]) == 0.3
    assert monitor.sent_stamp(FOREIGN) == 0.2
    assert monitor.sent_stamp([c + 0.01 for c in FOREIGN]) is None
    monitor.forget()
    assert monitor.sent_stamp(OURS) is None

"""companion.runtime.obedience: the failsafe policy's judgements on what the vehicle reports."""

from __future__ import annotations

import math
import time

import numpy as np
from link_peer import connected

from companion.follow_monitor import FollowMonitor
from companion.link import PX4_PROFILE, VehicleInfo, mavlink
from companion.runtime.obedience import ObedienceWatch, Verdict, disobedience
from companion.runtime.phase import Phase
from companion.state import VehicleState
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
REF = FigureEight(size_m=1.0, period_s=3.0, altitude_m=0.8).sample(0.0)
ARMED_OFFBOARD = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = 6 << 16


def _state(euler=(0.0, 0.0, 0.0), pos=None) -> VehicleState:
    pos = REF.pos_nwu_m if pos is None else np.array(pos, dtype=float)
    return VehicleState(1.0, pos, np.zeros(3), np.array(euler, dtype=float), np.zeros(3))


def _vehicle(base_mode=ARMED_OFFBOARD, custom_mode=OFFBOARD) -> VehicleInfo:
    info = VehicleInfo(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    info.base_mode, info.custom_mode, info.heartbeats = base_mode, custom_mode, 1
    return info


def test_a_vehicle_on_the_reference_and_upright_obeys():
    assert disobedience(_state(), REF, math.radians(75), 3.0) is None


def test_a_tilt_beyond_the_bound_is_not_following_the_commands():
    judgement = disobedience(_state(euler=(math.radians(80), 0.0, 0.0)), REF, math.radians(75), 3)
    assert judgement is not None and judgement.verdict is Verdict.DISTRUST
    assert judgement.detail == "tilt 80 deg beyond 75"


def test_a_vehicle_far_from_the_reference_is_not_following_the_commands():
    judgement = disobedience(
        _state(pos=REF.pos_nwu_m + np.array([0.0, 0.0, 4.0])), REF, math.radians(75), 3.0
    )
    assert judgement is not None and "4.00 m from the reference" in judgement.detail


def _watch() -> ObedienceWatch:
    return ObedienceWatch(NOMINAL, FollowMonitor(), motors=True)


def test_a_disarm_while_flying_is_distrusted_once_per_heartbeat():
    watch = _watch()
    vehicle = _vehicle()
    assert watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False) is None
    vehicle.base_mode, vehicle.heartbeats = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    assert judgement is not None and judgement.verdict is Verdict.DISTRUST
    assert judgement.kind == "disarmed"
    assert watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False) is None  # judged


def test_a_disarm_on_the_ground_in_the_landing_is_the_vehicles_own():
    watch = _watch()
    vehicle = _vehicle()
    watch.judge(vehicle, PX4_PROFILE, Phase.LANDING, True, True)
    vehicle.base_mode, vehicle.heartbeats = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.LANDING, True, True)
    assert judgement is not None and judgement.verdict is Verdict.LANDED


def test_leaving_offboard_once_seen_in_it_hands_the_vehicle_back():
    watch = _watch()
    vehicle = _vehicle()
    assert watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False) is None
    vehicle.custom_mode, vehicle.heartbeats = 4 << 16, 2  # AUTO
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    assert judgement is not None and judgement.verdict is Verdict.LEFT_MODE
    assert judgement.kind == "offboard lost"


def test_on_the_ground_during_the_trajectory_is_distrusted():
    watch = _watch()
    vehicle = _vehicle()
    vehicle.landed_state, vehicle.sys_states = mavlink.MAV_LANDED_STATE_ON_GROUND, 1
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    assert judgement is not None and judgement.kind == "landed"
    # the same report in the landing says nothing
    other = _watch()
    assert other.judge(vehicle, PX4_PROFILE, Phase.LANDING, True, False) is None


def _echo(vehicle: VehicleInfo, commands: list[float], t_s: float) -> None:
    """The vehicle reports ``commands`` (normalised) as PWM at vehicle time ``t_s``."""
    span = NOMINAL.pwm_max_us - NOMINAL.pwm_min_us
    vehicle.motor_echoes.append((t_s, tuple(NOMINAL.pwm_min_us + c * span for c in commands)))


def test_motor_outputs_off_after_following_are_a_disarm():
    follow = FollowMonitor()
    watch = ObedienceWatch(NOMINAL, follow, motors=True)
    vehicle = _vehicle()
    for k in range(3):
        follow.sent_motors([0.5] * 4, 1.0 + k * 0.004)
        _echo(vehicle, [0.5] * 4, 1.004 + k * 0.004)
        assert watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False) is None
    _echo(vehicle, [-0.1] * 4, 1.016)  # well below pwm_min: disarmed
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    assert judgement is not None and judgement.kind == "disarmed"


def test_every_echo_since_the_last_tick_is_judged_not_only_the_newest():
    follow = FollowMonitor()
    watch = ObedienceWatch(NOMINAL, follow, motors=True)
    vehicle = _vehicle()
    follow.sent_motors([0.5] * 4, 1.0)
    follow.sent_motors([0.52] * 4, 1.004)
    # two ticks' worth of echoes read at once: ours, a flood's, ours, a flood's
    for t_s, commands in ((1.004, [0.5] * 4), (1.008, [0.9, 0.1, 0.1, 0.9]),
                          (1.012, [0.52] * 4), (1.016, [0.9, 0.1, 0.1, 0.9])):  # fmt: skip
        _echo(vehicle, commands, t_s)
    judgement = watch.judge(vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    assert judgement is not None and judgement.kind == "not following commands"
    assert vehicle.motor_echoes == []


# ----- the motor path's ATTITUDE_TARGET, over real UDP from a pymavlink vehicle end -----------

TILTED_NED_FRD = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]
"""A third party's attitude setpoint as PX4 echoes it: 34 deg of roll."""
YAWED_LEVEL_NED_FRD = [math.cos(0.5), 0.0, 0.0, math.sin(0.5)]
"""A level hold at a heading of 57 deg."""


def _pump_until(link, done) -> None:
    deadline = time.monotonic() + 2.0
    while not done() and time.monotonic() < deadline:
        link.pump(0.05)
    assert done(), "the vehicle's frames never arrived"


def _motor_path_after_an_exact_echo(peer, custom_mode=OFFBOARD):
    """A link to ``peer`` (the vehicle, armed in ``custom_mode``) and a watch on the motor
    path that has seen the vehicle fly one motor command exactly, at vehicle time 1.004 s."""
    link = connected(peer)
    peer.mav.heartbeat_send(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, ARMED_OFFBOARD, custom_mode, 4
    )
    _pump_until(link, lambda: link.vehicle.heartbeats >= 2)
    follow = FollowMonitor()
    watch = ObedienceWatch(NOMINAL, follow, motors=True)
    follow.sent_motors([0.5] * 4, 1.0)
    span = NOMINAL.pwm_max_us - NOMINAL.pwm_min_us
    peer.mav.actuator_output_status_send(1_004_000, 4, [NOMINAL.pwm_min_us + 0.5 * span] * 32)
    _pump_until(link, lambda: link.vehicle.motor_echoes)
    assert watch.judge(link.vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False) is None
    assert follow.exact == 1
    return link, watch


def _targets(peer, link, q_ned_frd, times_ms) -> None:
    for t_ms in times_ms:
        peer.mav.attitude_target_send(t_ms, 0, q_ned_frd, 0.0, 0.0, 0.0, 0.6)
    _pump_until(link, lambda: len(link.vehicle.attitude_echoes) >= len(times_ms))


def test_tilted_attitude_targets_on_the_motor_path_are_someone_elses_setpoint(peer):
    link, watch = _motor_path_after_an_exact_echo(peer)
    # 200 ms after the proven command: its motor outputs could be the vehicle's own hold,
    # the tilted target cannot
    _targets(peer, link, TILTED_NED_FRD, (1200, 1204))
    judgement = watch.judge(link.vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    link.close()
    assert judgement is not None and judgement.verdict is Verdict.DISTRUST
    assert judgement.detail == "ATTITUDE_TARGET tilted 34 deg while flying motor commands"


def test_level_attitude_targets_on_the_motor_path_are_the_vehicles_own_hold(peer):
    link, watch = _motor_path_after_an_exact_echo(peer)
    _targets(peer, link, YAWED_LEVEL_NED_FRD, (1200, 1204, 1208))
    judgement = watch.judge(link.vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    link.close()
    assert judgement is None and watch.follow.foreign == 0


def test_motor_path_attitude_targets_out_of_the_control_mode_are_the_vehicles_own(peer):
    link, watch = _motor_path_after_an_exact_echo(peer, custom_mode=4 << 16)  # AUTO
    _targets(peer, link, TILTED_NED_FRD, (1200, 1204))
    judgement = watch.judge(link.vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
    link.close()
    assert judgement is None or judgement.verdict is not Verdict.DISTRUST
    assert watch.follow.foreign == 0


# ----- a motor flood flown in single cycles between ours, over real UDP -----------------------

FLOOD = [0.7, 0.3, 0.3, 0.7]
"""The third party's motor command: 0.2 from ours, beyond a near echo's 0.15."""


def _interleaved_flood(peer, rounds_us: bool) -> tuple[ObedienceWatch, list]:
    """The vehicle (``peer``) flies ours late (each answers the state of 1.0 s: no echo proves
    a recent receipt) with the flood in single cycles between, reporting PWM rounded to whole
    microseconds when ``rounds_us``; the judgement after each echo, with its vehicle time."""
    link = connected(peer)
    follow = FollowMonitor()
    watch = ObedienceWatch(NOMINAL, follow, motors=True)
    span = NOMINAL.pwm_max_us - NOMINAL.pwm_min_us
    judgements = []
    for k, (t_us, flood) in enumerate(
        ((1_004_000, False), (1_040_000, True), (1_044_000, False), (1_072_000, True))
    ):
        outputs = FLOOD if flood else [0.5037 + 0.01 * k] * 4
        if not flood:
            follow.sent_motors(outputs, 1.0)
        pwm = [NOMINAL.pwm_min_us + c * span for c in outputs]
        pwm = [float(round(p)) if rounds_us else p for p in pwm]
        peer.mav.actuator_output_status_send(t_us, 4, pwm + [0.0] * 28)
        _pump_until(link, lambda: link.vehicle.motor_echoes)
        judgement = watch.judge(link.vehicle, PX4_PROFILE, Phase.TRAJECTORY, True, False)
        judgements.append((t_us / 1e6, judgement))
    link.close()
    return watch, judgements


def test_a_flood_flown_in_single_cycles_between_ours_is_judged_within_a_tenth_of_a_second(peer):
    watch, judgements = _interleaved_flood(peer, rounds_us=False)
    decided = [(t_s, j) for t_s, j in judgements if j is not None]
    assert len(decided) == 1, judgements
    t_s, judgement = decided[0]
    assert judgement.verdict is Verdict.DISTRUST and "interleaved with ours" in judgement.detail
    assert t_s - 1.040 < 0.1  # from the first cycle that flew the flood
    assert watch.follow.foreign == 2


def test_repeated_outputs_prove_nothing_on_a_link_that_rounds_to_whole_microseconds(peer):
    watch, judgements = _interleaved_flood(peer, rounds_us=True)
    assert [j for _t, j in judgements] == [None] * 4
    assert watch.follow.exact == 2 and watch.follow.foreign == 0

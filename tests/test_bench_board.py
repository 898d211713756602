"""The board's protocol state machine (what the firmware does), driven with explicit times."""

import pytest

from bench import protocol as p
from bench.board import WATCHDOG_S, BoardConfig, BoardCore


def _replies(out):
    return [p.decode(line) for line in out[0]]


def _session(now=0.0):
    board = BoardCore(BoardConfig(ready_repeat_s=1.0), now)
    _replies(board.on_line(p.encode(p.Hello()), now))
    return board


def test_board_announces_ready_until_hello_then_answers_version():
    board = BoardCore(BoardConfig(ready_repeat_s=1.0))
    assert _replies(board.tick(0.0)) == [p.Ready(p.PROTOCOL_VERSION, "virtual-rig")]
    assert _replies(board.tick(0.5)) == []
    assert _replies(board.tick(1.0)) == [p.Ready(p.PROTOCOL_VERSION, "virtual-rig")]
    (ver,) = _replies(board.on_line(p.encode(p.Hello()), 1.1))
    assert isinstance(ver, p.Version) and ver.motors == 4 and ver.r_m_ohm == 10000
    assert _replies(board.tick(2.5)) == []


def test_board_refuses_another_protocol_version():
    board = BoardCore(BoardConfig())
    (err,) = _replies(board.on_line(p.encode(p.Hello(99)), 0.0))
    assert err == p.Err("VERSION", f"board speaks {p.PROTOCOL_VERSION}")
    assert not board.in_session


def test_pwm_above_minimum_needs_arm():
    board = _session()
    (err,) = _replies(board.on_line(p.encode(p.Pwm(1, 1500)), 0.1))
    assert err.code == "NOT_ARMED"
    assert board.pwm_us[0] == 1000
    board.on_line(p.encode(p.Arm()), 0.2)
    (ack,) = _replies(board.on_line(p.encode(p.Pwm(1, 1500)), 0.3))
    assert ack == p.Ack("PWM", ("1", "1500"))
    assert board.pwm_us[0] == 1500


def test_only_one_motor_runs_at_a_time():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.1)
    board.on_line(p.encode(p.Pwm(1, 1400)), 0.1)
    (err,) = _replies(board.on_line(p.encode(p.Pwm(2, 1400)), 0.2))
    assert err.code == "BUSY"


def test_watchdog_stops_and_latches_after_500_ms_without_a_valid_line():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.0)
    board.on_line(p.encode(p.Pwm(1, 1600)), 0.1)
    assert _replies(board.tick(0.1 + WATCHDOG_S - 0.001)) == []
    out, events = board.tick(0.1 + WATCHDOG_S)
    assert [p.decode(line) for line in out] == [p.WatchdogFired(600)]
    assert {e.kind for e in events} >= {"motor_stop", "watchdog", "disarm"}
    assert board.pwm_us[0] == 1000 and not board.armed
    (err,) = _replies(board.on_line(p.encode(p.Pwm(1, 1600)), 0.7))
    assert err.code == "LATCHED"
    board.on_line(p.encode(p.Arm()), 0.8)
    (ack,) = _replies(board.on_line(p.encode(p.Pwm(1, 1600)), 0.9))
    assert isinstance(ack, p.Ack)


def test_bad_lines_do_not_feed_the_watchdog():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.0)
    board.on_line(p.encode(p.Pwm(1, 1600)), 0.0)
    for t, junk in ((0.2, b"$PING,1*00"), (0.3, b"$PING,1"), (0.4, b"garbage")):
        (err,) = _replies(board.on_line(junk, t))
        assert err.code in ("CHECKSUM", "TRUNCATED", "FRAMING")
    _, events = board.tick(WATCHDOG_S)
    assert any(e.kind == "watchdog" for e in events)


def test_pings_keep_the_motor_running():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.0)
    board.on_line(p.encode(p.Pwm(1, 1600)), 0.0)
    for k in range(1, 30):
        board.on_line(p.encode(p.Ping(k)), 0.1 * k)
        _, events = board.tick(0.1 * k + 0.05)
        assert not events
    assert board.armed and board.pwm_us[0] == 1600


def test_link_loss_stops_at_once():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.0)
    board.on_line(p.encode(p.Pwm(3, 1700)), 0.0)
    events = board.link_lost(0.05)
    assert next((e.kind, e.t_s) for e in events) == ("motor_stop", 0.05)
    assert board.pwm_us[2] == 1000


@pytest.mark.parametrize("supports", [True, False])
def test_known_load_needs_a_load_changer(supports):
    board = BoardCore(BoardConfig(supports_load=supports))
    board.on_line(p.encode(p.Hello()), 0.0)
    (reply,) = _replies(board.on_line(p.encode(p.Load(100.0)), 0.1))
    if supports:
        assert reply == p.Ack("LOAD", ("100",)) and board.load_g == 100.0
    else:
        assert reply.code == "UNSUPPORTED" and board.load_g is None


def test_a_stream_period_the_link_cannot_carry_is_raised_and_acknowledged():
    board = BoardCore(BoardConfig(fields="", link_baud=115200))
    board.on_line(p.encode(p.Hello()), 0.0)
    assert _replies(board.on_line(p.encode(p.Stream(2)), 0.0)) == [p.Ack("STREAM", ("7",))]
    assert board.stream_period_s == pytest.approx(0.007)
    assert _replies(board.on_line(p.encode(p.Stream(20)), 0.0)) == [p.Ack("STREAM", ("20",))]
    assert _replies(board.on_line(p.encode(p.Stream(0)), 0.0)) == [p.Ack("STREAM", ("0",))]


def test_a_pty_link_carries_any_period():
    board = _session()
    assert _replies(board.on_line(p.encode(p.Stream(1)), 0.0)) == [p.Ack("STREAM", ("1",))]


def test_hello_is_answered_in_mid_session_with_a_fresh_session():
    board = _session()
    board.on_line(p.encode(p.Arm()), 0.1)
    (ver,) = _replies(board.on_line(p.encode(p.Hello()), 0.2))
    assert isinstance(ver, p.Version) and not board.armed


def test_a_board_that_keeps_its_own_time_refuses_a_step():
    board = _session()
    (err,) = _replies(board.on_line(p.encode(p.Step(100)), 0.1))
    assert err.code == "UNSUPPORTED" and board.step_s == 0.0


def test_a_lockstep_board_takes_steps_for_its_shell_and_they_feed_the_watchdog():
    board = BoardCore(BoardConfig(lockstep=True))
    board.on_line(p.encode(p.Hello()), 0.0)
    board.on_line(p.encode(p.Arm()), 0.0)
    board.on_line(p.encode(p.Pwm(1, 1500)), 0.0)
    assert _replies(board.on_line(p.encode(p.Step(40)), 0.3)) == []  # ACKed after the step
    assert board.step_s == pytest.approx(0.040)
    board.on_line(p.encode(p.Step(60)), 0.3)
    assert board.step_s == pytest.approx(0.100)
    assert p.decode(board.step_done(0.4)) == p.Ack("STEP", ("400",))
    assert board.step_s == 0.0
    assert _replies(board.tick(0.3 + WATCHDOG_S - 0.001)) == []
    assert board.armed

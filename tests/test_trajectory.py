"""Trajectories: figure-eight, hover, transition, sequence; derivatives against finite differences."""

import itertools

import numpy as np
import pytest

from companion.trajectory import (
    FigureEight,
    Hover,
    TrajectoryError,
    TrajectorySequence,
    Transition,
)


def _vec(p, name):
    if name == "yaw":
        return np.array([p.yaw_rad, p.yaw_rate_rad_s, p.yaw_acc_rad_s2])
    return getattr(p, name)


def _check_derivatives(traj, times, h=1e-5, tol=2e-4):
    chain = ["pos_nwu_m", "vel_nwu_m_s", "acc_nwu_m_s2", "jerk_nwu_m_s3", "snap_nwu_m_s4"]
    for t in times:
        lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        for a, b in itertools.pairwise(chain):
            fd = (_vec(hi, a) - _vec(lo, a)) / (2 * h)
            scale = 1.0 + np.max(np.abs(_vec(mid, b)))
            assert np.allclose(fd, _vec(mid, b), atol=tol * scale), (t, a, b)
        fd_yaw = (hi.yaw_rad - lo.yaw_rad) / (2 * h)
        assert fd_yaw == pytest.approx(mid.yaw_rate_rad_s, abs=tol)
        fd_yaw2 = (hi.yaw_rate_rad_s - lo.yaw_rate_rad_s) / (2 * h)
        assert fd_yaw2 == pytest.approx(mid.yaw_acc_rad_s2, abs=tol * (1 + abs(mid.yaw_acc_rad_s2)))


def test_figure_eight_derivatives_match_finite_differences():
    eight = FigureEight(size_m=3.0, period_s=6.0, ramp_s=1.0, yaw_amplitude_rad=0.5)
    times = np.concatenate([np.linspace(0.15, 1.05, 7), np.linspace(1.2, 6.0, 9), [6.6, 6.9]])
    _check_derivatives(eight, times)


def test_figure_eight_holds_then_moves_and_ends_at_rest_where_it_began():
    eight = FigureEight(size_m=2.0, period_s=5.0, altitude_m=1.2, hold_s=0.1, ramp_s=0.5)
    start = eight.sample(0.0)
    assert np.allclose(start.pos_nwu_m, [0.0, 0.0, 1.2])
    assert np.allclose(eight.sample(0.1).vel_nwu_m_s, 0.0)
    assert np.linalg.norm(eight.sample(2.0).vel_nwu_m_s) > 0.5
    end = eight.sample(eight.duration_s)
    assert np.allclose(end.pos_nwu_m, start.pos_nwu_m, atol=1e-9)
    assert np.allclose(end.vel_nwu_m_s, 0.0, atol=1e-9)
    assert eight.duration_s == pytest.approx(0.1 + 5.0 + 0.5)


def test_figure_eight_spans_its_size_and_half_its_size():
    eight = FigureEight(size_m=4.0, period_s=8.0, ramp_s=0.0, yaw_amplitude_rad=0.0)
    pos = np.array([eight.sample(t).pos_nwu_m for t in np.linspace(0, eight.duration_s, 2001)])
    assert np.ptp(pos[:, 0]) == pytest.approx(4.0, rel=1e-3)
    assert np.ptp(pos[:, 1]) == pytest.approx(2.0, rel=1e-3)


def test_figure_eight_rejects_bad_settings():
    with pytest.raises(TrajectoryError):
        FigureEight(period_s=0.0)
    with pytest.raises(TrajectoryError):
        FigureEight(size_m=float("nan"))


def test_transition_is_smooth_and_reaches_its_end():
    tr = Transition((0.0, 0.0, 0.0), (1.0, -2.0, 1.5), 3.0, start_yaw_rad=0.0, end_yaw_rad=0.8)
    _check_derivatives(tr, np.linspace(0.1, 2.9, 11))
    end = tr.sample(3.0)
    assert np.allclose(end.pos_nwu_m, [1.0, -2.0, 1.5])
    assert np.allclose(end.vel_nwu_m_s, 0.0) and end.yaw_rad == pytest.approx(0.8)


def test_sequence_takeoff_eight_landing_is_continuous():
    eight = FigureEight(size_m=2.0, period_s=6.0, altitude_m=1.5)
    ground = (0.0, 0.0, 0.0)
    seq = TrajectorySequence(
        [
            Transition(ground, tuple(eight.start_pos_nwu_m), 3.0),
            eight,
            Hover(tuple(eight.start_pos_nwu_m), 0.0, 1.0),
            Transition(tuple(eight.start_pos_nwu_m), ground, 3.0),
        ]
    )
    assert seq.duration_s == pytest.approx(3.0 + eight.duration_s + 1.0 + 3.0)
    ts = np.linspace(0.0, seq.duration_s, 4001)
    pos = np.array([seq.sample(t).pos_nwu_m for t in ts])
    assert np.max(np.abs(np.diff(pos, axis=0))) < 0.02
    assert np.allclose(seq.sample(seq.duration_s + 5).pos_nwu_m, ground)
    assert seq.sample(4.0).t_s == 4.0

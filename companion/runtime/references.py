"""The references the runtime flies: the trajectory (its heading shifted to the vehicle's),
the take-off, the brake to a hold, the landing descent.

:class:`Brake` and :func:`landing_descent` are pure: a reference is a function of local time.
:class:`ReferenceFollower` is the one the runtime follows now, sampled on the vehicle's clock,
with the next period's point prefetched after a setpoint went out."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from companion.control import Trajectory, TrajectoryPoint
from companion.runtime.config import RuntimeConfigError
from companion.state import VehicleState
from companion.trajectory import Transition, transition_duration_s

MS_PER_S = 1000.0
Reference = Callable[[float], TrajectoryPoint]
"""A reference: the point at a local time, s."""


@dataclass(frozen=True)
class Brake:
    """From a moving reference point to rest in ``duration_s`` (quintic per axis and yaw).

    It starts at the point's position, velocity and acceleration and ends at rest where a
    constant deceleration would stop, ``pos + vel * duration / 2``. Time is local.
    """

    start: TrajectoryPoint
    duration_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise RuntimeConfigError(f"Brake.duration_s must be > 0, got {self.duration_s}")

    @property
    def end_pos_nwu_m(self) -> np.ndarray:
        """Where it stops."""
        return self.start.pos_nwu_m + 0.5 * self.duration_s * self.start.vel_nwu_m_s

    @property
    def end_yaw_rad(self) -> float:
        """The heading it stops at."""
        return self.start.yaw_rad + 0.5 * self.duration_s * self.start.yaw_rate_rad_s

    def _coefficients(self, p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray):
        T = self.duration_s
        d = p1 - p0
        c3 = (20 * d - 12 * v0 * T - 3 * a0 * T**2) / (2 * T**3)
        c4 = (-30 * d + 16 * v0 * T + 3 * a0 * T**2) / (2 * T**4)
        c5 = (12 * d - 6 * v0 * T - a0 * T**2) / (2 * T**5)
        return p0, v0, a0 / 2, c3, c4, c5

    @cached_property
    def _polynomial(self) -> tuple[np.ndarray, ...]:
        # Computed once per brake, not once per control tick.
        s = self.start
        p0 = np.append(s.pos_nwu_m, s.yaw_rad)
        v0 = np.append(s.vel_nwu_m_s, s.yaw_rate_rad_s)
        a0 = np.append(s.acc_nwu_m_s2, s.yaw_acc_rad_s2)
        p1 = np.append(self.end_pos_nwu_m, self.end_yaw_rad)
        return self._coefficients(p0, v0, a0, p1)

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference ``t_s`` seconds after braking began (at rest after the end)."""
        t = min(max(t_s, 0.0), self.duration_s)
        c0, c1, c2, c3, c4, c5 = self._polynomial
        pos = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
        acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
        jerk = 6 * c3 + t * (24 * c4 + t * 60 * c5)
        snap = 24 * c4 + t * 120 * c5
        if t_s >= self.duration_s:
            vel = np.zeros(4)
            acc = np.zeros(4)
            jerk = np.zeros(4)
            snap = np.zeros(4)
        return TrajectoryPoint(
            t_s=t_s,
            pos_nwu_m=pos[:3],
            vel_nwu_m_s=vel[:3],
            acc_nwu_m_s2=acc[:3],
            jerk_nwu_m_s3=jerk[:3],
            snap_nwu_m_s4=snap[:3],
            yaw_rad=float(pos[3]),
            yaw_rate_rad_s=float(vel[3]),
            yaw_acc_rad_s2=float(acc[3]),
        )


def landing_descent(
    start: TrajectoryPoint,
    ground_z_m: float,
    brake_s: float,
    descent_speed_m_s: float,
) -> tuple[Reference, float]:
    """(reference, duration s) from a moving point to ``ground_z_m`` (NWU z): a
    :class:`Brake` of ``brake_s``, then a straight descent at ``descent_speed_m_s`` at the
    heading the brake stops at."""
    brake = Brake(start, brake_s)
    stop = brake.end_pos_nwu_m
    end = np.array([stop[0], stop[1], ground_z_m])
    duration = transition_duration_s(stop[2] - ground_z_m, descent_speed_m_s, 1.0)
    yaw = brake.end_yaw_rad
    descent = Transition(tuple(stop), tuple(end), duration, yaw, yaw)

    def fn(t: float) -> TrajectoryPoint:
        return brake.sample(t) if t < brake_s else descent.sample(t - brake_s)

    return fn, brake_s + duration


def yaw_shifted(trajectory: Trajectory, shift_rad: float) -> Reference:
    """The trajectory's reference with its heading shifted by ``shift_rad`` (the take-off
    turns the trajectory to the heading the vehicle stood at)."""
    sample = trajectory.sample
    if shift_rad == 0.0:
        return sample

    def fn(t: float) -> TrajectoryPoint:
        p = sample(t)
        return p.with_yaw(p.yaw_rad + shift_rad)

    return fn


def at_rest(state: VehicleState) -> TrajectoryPoint:
    """A reference point at rest where the vehicle is, at its heading."""
    zero = np.zeros(3)
    return TrajectoryPoint(
        state.t_s, state.pos_nwu_m, zero, zero, zero, zero, state.euler_rad[2], 0, 0
    )


class ReferenceFollower:
    """The reference the flight follows now, on the vehicle's clock.

    ``period_ms``: the control period in whole milliseconds (the telemetry's resolution),
    which lets :meth:`prefetch` sample the next period's point ahead of time; None when
    the period is not a whole number of milliseconds (no prefetching)."""

    def __init__(self, period_ms: int | None) -> None:
        self.period_ms = period_ms
        self.fn: Reference | None = None
        self.t0_s = 0.0
        """When the current reference began (vehicle time)."""
        self.end_s = math.inf
        """When it ends (vehicle time)."""
        self.last: TrajectoryPoint | None = None
        self._next: tuple[float, TrajectoryPoint] | None = None

    def follow(self, fn: Reference, t0_s: float, duration_s: float) -> None:
        """Follow ``fn`` from vehicle time ``t0_s`` for ``duration_s``."""
        self.fn = fn
        self.t0_s = t0_s
        self.end_s = t0_s + duration_s
        self._next = None

    def at(self, t_s: float) -> TrajectoryPoint:
        """The reference at vehicle time ``t_s`` (the prefetched point when it is for then)."""
        assert self.fn is not None
        ahead = self._next
        ref = ahead[1] if ahead is not None and ahead[0] == t_s else self.fn(t_s - self.t0_s)
        self._next = None
        self.last = ref
        return ref

    def prefetch(self, t_s: float) -> None:
        """Sample the reference for the next period's expected state time now, after the
        setpoint went out: the vehicle is busy then, and the next tick finds it ready.

        The reference is a function of time only, so a prefetched point is the point the
        tick would compute; a state at another time computes its own."""
        step_ms = self.period_ms
        if step_ms is None or self.fn is None:
            return
        # The states' times are whole milliseconds over MS_PER_S (link.state_from_fields).
        t_next = (round(t_s * MS_PER_S) + step_ms) / MS_PER_S
        self._next = (t_next, self.fn(t_next - self.t0_s))

"""Reference trajectories in NWU with analytic derivatives up to snap.

- :class:`FigureEight`: the paper's manoeuvre (section 5): a hold (0.1 s by default) at the
  crossing point, then a figure-eight (lemniscate of Gerono) in the horizontal plane,
  x = a sin(phase), y = (a/2) sin(2 phase), with size, period, altitude and yaw settable.
  Yaw oscillates, psi = psi0 + A sin(k phase), because identifying Iz and the products of
  inertia needs yaw acceleration. The phase rate ramps up (and down at the end) with a
  septic smoothstep over ``ramp_s`` so every derivative up to snap stays continuous; with
  ``ramp_s = 0`` the eight starts abruptly, as in the paper.
- :class:`Hover`: hold a point and a heading.
- :class:`Transition`: point to point with a septic (minimum-snap-like) polynomial, zero
  velocity, acceleration and jerk at both ends.
- :class:`TrajectorySequence`: segments one after another (take-off, eight, landing).

Every ``sample(t_s)`` takes seconds since the trajectory's start and is a pure function.
Before the start it returns the first point, after the end the last one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.control import Trajectory, TrajectoryPoint
from companion.errors import CompanionError

__all__ = [
    "FigureEight",
    "Hover",
    "TrajectoryError",
    "TrajectorySequence",
    "Transition",
    "smoothstep7",
]


class TrajectoryError(CompanionError, ValueError):
    """A trajectory was built with impossible settings."""


def smoothstep7(u: float) -> tuple[float, float, float, float, float]:
    """The septic smoothstep s(u) on [0, 1] and its derivatives d^k s / du^k, k = 1..4.

    s(0) = 0, s(1) = 1, and the first three derivatives vanish at both ends.
    """
    if u <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 840.0 if u == 0.0 else 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    return (
        u4 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3),
        u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3),
        u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3),
        u * (840.0 - 5040.0 * u + 8400.0 * u2 - 4200.0 * u3),
        840.0 - 10080.0 * u + 25200.0 * u2 - 16800.0 * u3,
    )


def _smoothstep7_integral(u: float) -> float:
    """Integral of :func:`smoothstep7` from 0 to u (equals 1/2 at u = 1)."""
    u = min(max(u, 0.0), 1.0)
    u5 = u**5
    return u5 * (7.0 - 14.0 * u + 10.0 * u * u - 2.5 * u**3)


def _sin_derivatives(
    k: float, phase: float, p1: float, p2: float, p3: float, p4: float
) -> tuple[float, float, float, float, float]:
    """sin(k*phase(t)) and its time derivatives 1..4 (Faa di Bruno), from phase's derivatives."""
    s, c = math.sin(k * phase), math.cos(k * phase)
    k2, k3, k4 = k * k, k * k * k, k**4
    return (
        s,
        k * c * p1,
        -k2 * s * p1 * p1 + k * c * p2,
        -k3 * c * p1**3 - 3.0 * k2 * s * p1 * p2 + k * c * p3,
        k4 * s * p1**4
        - 6.0 * k3 * c * p1 * p1 * p2
        - 3.0 * k2 * s * p2 * p2
        - 4.0 * k2 * s * p1 * p3
        + k * c * p4,
    )


def _point(
    t_s: float,
    pos: Sequence[float],
    vel: Sequence[float],
    acc: Sequence[float],
    jerk: Sequence[float],
    snap: Sequence[float],
    yaw: Sequence[float],
) -> TrajectoryPoint:
    return TrajectoryPoint.from_flat(
        t_s,
        np.array((*pos, *vel, *acc, *jerk, *snap), dtype=float),
        float(yaw[0]),
        float(yaw[1]),
        float(yaw[2]),
    )


@dataclass(frozen=True)
class FigureEight:
    """The paper's hold-then-eight manoeuvre (see the module docstring).

    Attributes:
        size_m: extent of the eight along x (north); it is half as wide along y.
        period_s: time for one eight at full speed.
        altitude_m: height z (NWU, up) of the eight.
        center_nwu_m: (x, y) of the crossing point, where the vehicle starts and ends.
        yaw0_rad: mean heading psi.
        yaw_amplitude_rad: amplitude of the yaw oscillation (0: constant heading).
        yaw_cycles_per_eight: yaw oscillations per eight (k of the module docstring).
        hold_s: the initial hold at the start point (paper: 0.1 s).
        ramp_s: time over which the phase rate ramps up at the start and down at the end.
        laps: number of eights flown.
    """

    size_m: float = 3.0
    period_s: float = 8.0
    altitude_m: float = 1.5
    center_nwu_m: tuple[float, float] = (0.0, 0.0)
    yaw0_rad: float = 0.0
    yaw_amplitude_rad: float = 0.6
    yaw_cycles_per_eight: float = 2.0
    hold_s: float = 0.1
    ramp_s: float = 1.0
    laps: float = 1.0

    def __post_init__(self) -> None:
        checks = {
            "size_m": self.size_m >= 0,
            "period_s": self.period_s > 0,
            "hold_s": self.hold_s >= 0,
            "ramp_s": self.ramp_s >= 0,
            "laps": self.laps > 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not ok or not math.isfinite(value):
                raise TrajectoryError(f"FigureEight.{name} out of range: {value!r}")
        if 2.0 * self.ramp_s > self.laps * self.period_s + self.ramp_s:
            raise TrajectoryError("FigureEight.ramp_s is longer than the manoeuvre itself")

    @property
    def duration_s(self) -> float:
        """The whole manoeuvre: the hold, the laps and the ramp down, s."""
        return self.hold_s + self.laps * self.period_s + self.ramp_s

    @property
    def start_pos_nwu_m(self) -> np.ndarray:
        """Where the eight starts (and ends): its crossing point at the altitude."""
        return np.array([self.center_nwu_m[0], self.center_nwu_m[1], self.altitude_m])

    def _phase(self, tau: float) -> tuple[float, float, float, float, float]:
        """Phase and its time derivatives 1..4 at tau seconds after the hold."""
        w = 2.0 * math.pi / self.period_s
        ramp = self.ramp_s
        motion = self.laps * self.period_s + ramp
        total = 2.0 * math.pi * self.laps
        if tau <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if tau >= motion:
            return total, 0.0, 0.0, 0.0, 0.0
        if ramp > 0.0 and tau < ramp:
            u = tau / ramp
            s0, s1, s2, s3, _ = smoothstep7(u)
            return (w * ramp * _smoothstep7_integral(u), w * s0, w * s1 / ramp,
                    w * s2 / ramp**2, w * s3 / ramp**3)  # fmt: skip
        if ramp > 0.0 and tau > motion - ramp:
            u = (motion - tau) / ramp
            s0, s1, s2, s3, _ = smoothstep7(u)
            return (total - w * ramp * _smoothstep7_integral(u), w * s0, -w * s1 / ramp,
                    w * s2 / ramp**2, -w * s3 / ramp**3)  # fmt: skip
        return w * (tau - 0.5 * ramp), w, 0.0, 0.0, 0.0

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference at ``t_s`` seconds after the start (see the class docstring)."""
        ph = self._phase(t_s - self.hold_s)
        a = 0.5 * self.size_m
        b = 0.25 * self.size_m
        sx = _sin_derivatives(1.0, *ph)
        sy = _sin_derivatives(2.0, *ph)
        k_yaw = self.yaw_cycles_per_eight
        sp = sy if k_yaw == 2.0 else _sin_derivatives(k_yaw, *ph)
        cx, cy = self.center_nwu_m
        z = self.altitude_m
        amp = self.yaw_amplitude_rad
        return _point(
            t_s,
            (cx + a * sx[0], cy + b * sy[0], z),
            (a * sx[1], b * sy[1], 0.0),
            (a * sx[2], b * sy[2], 0.0),
            (a * sx[3], b * sy[3], 0.0),
            (a * sx[4], b * sy[4], 0.0),
            (self.yaw0_rad + amp * sp[0], amp * sp[1], amp * sp[2]),
        )


@dataclass(frozen=True)
class Hover:
    """Hold ``pos_nwu_m`` and heading ``yaw_rad`` for ``duration_s``."""

    pos_nwu_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    duration_s: float = 1.0

    def __post_init__(self) -> None:
        if not (self.duration_s >= 0 and math.isfinite(self.duration_s)):
            raise TrajectoryError(f"Hover.duration_s out of range: {self.duration_s!r}")

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The held point (time only stamps it)."""
        zero = (0.0, 0.0, 0.0)
        return _point(t_s, self.pos_nwu_m, zero, zero, zero, zero, (self.yaw_rad, 0.0, 0.0))


SEPTIC_PEAK_SPEED = 35.0 / 16.0
"""Peak speed of a :class:`Transition` over its mean speed (the septic smoothstep's s'(1/2))."""


def transition_duration_s(distance_m: float, max_speed_m_s: float, minimum_s: float) -> float:
    """Time for a :class:`Transition` over ``distance_m`` whose peak speed stays at or below
    ``max_speed_m_s``, and at least ``minimum_s``."""
    return max(minimum_s, SEPTIC_PEAK_SPEED * abs(distance_m) / max_speed_m_s)


@dataclass(frozen=True)
class Transition:
    """From rest at (start, yaw) to rest at (end, yaw) in ``duration_s`` (septic profile)."""

    start_nwu_m: tuple[float, float, float]
    end_nwu_m: tuple[float, float, float]
    duration_s: float
    start_yaw_rad: float = 0.0
    end_yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise TrajectoryError(f"Transition.duration_s must be > 0, got {self.duration_s!r}")

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference ``t_s`` seconds after the transition began."""
        T = self.duration_s
        s = smoothstep7(t_s / T)
        if t_s >= T:
            s = (1.0, 0.0, 0.0, 0.0, 0.0)
        scale = (1.0, 1.0 / T, 1.0 / T**2, 1.0 / T**3, 1.0 / T**4)
        d = [e - b for b, e in zip(self.start_nwu_m, self.end_nwu_m, strict=True)]
        pos = [b + di * s[0] for b, di in zip(self.start_nwu_m, d, strict=True)]
        der = [[di * s[k] * scale[k] for di in d] for k in range(1, 5)]
        dy = self.end_yaw_rad - self.start_yaw_rad
        yaw = (self.start_yaw_rad + dy * s[0], dy * s[1] * scale[1], dy * s[2] * scale[2])
        return _point(t_s, pos, der[0], der[1], der[2], der[3], yaw)


class TrajectorySequence:
    """Segments flown one after another; ``sample`` dispatches on time.

    Each segment is sampled with its own local time (seconds since it began).
    """

    def __init__(self, segments: Sequence[Trajectory]) -> None:
        if not segments:
            raise TrajectoryError("a trajectory sequence needs at least one segment")
        self.segments = tuple(segments)
        starts = [0.0]
        for seg in self.segments:
            starts.append(starts[-1] + float(seg.duration_s))
        self.starts_s = tuple(starts[:-1])
        self.duration_s = starts[-1]

    def segment_index(self, t_s: float) -> int:
        """Index of the segment flying at ``t_s``."""
        for i in range(len(self.segments) - 1, -1, -1):
            if t_s >= self.starts_s[i]:
                return i
        return 0

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference at ``t_s`` seconds after the sequence's start."""
        i = self.segment_index(t_s)
        local = t_s - self.starts_s[i]
        seg = self.segments[i]
        local = min(local, float(seg.duration_s)) if i == len(self.segments) - 1 else local
        p = seg.sample(max(local, 0.0))
        return p.at_time(t_s)

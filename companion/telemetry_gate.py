"""The plausibility gate on telemetry: is a state one the vehicle could have reported?

Pure: numbers in, a verdict out. The runtime offers it every fresh state (the vehicle's
clock ``t_s`` and the wall time ``wall_s`` at which the companion noticed it) and flies only
on states that pass; a state that fails is a failsafe, never a control input.

A state passes when

- every number is finite and within the bounds of a multirotor (position, speed, angles,
  body rates: :class:`GateLimits`);
- against the last state that passed: its time moved forward, by no more than the wall
  time since then allows (``max_ahead_s`` plus ``max_clock_ratio`` times the wall time;
  a lock-step vehicle may run faster than the wall, never by a thousand seconds in one
  message); the position moved by no more than the speed bound allows over that time
  (plus a margin for noise); each Euler angle by no more than the rate bound allows.

:mod:`companion.follow_monitor` asks the other question: does the vehicle fly the setpoints
the companion sent, as its echoes (ATTITUDE_TARGET, the motor outputs) say?
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.errors import CompanionError
from companion.state import VehicleState

TWO_PI = 2.0 * math.pi
ANGLE_SLACK_RAD = 1e-6
"""Euler angles may pass their range by this much (float conversions at the wrap)."""
ROLL_YAW_BOUND_RAD = math.pi + ANGLE_SLACK_RAD
PITCH_BOUND_RAD = math.pi / 2 + ANGLE_SLACK_RAD


class GateLimitsError(CompanionError, ValueError):
    """A gate limit that is not a finite positive number."""


@dataclass(frozen=True)
class GateLimits:
    """What a multirotor can report (SI units, the paper's frames)."""

    max_abs_pos_m: float = 10_000.0
    """Farthest a position may be from the local origin, per axis."""
    max_speed_m_s: float = 30.0
    """Fastest the vehicle can move, per axis (bounds the velocity and the position jump)."""
    max_rate_rad_s: float = 35.0
    """Fastest body rate, per axis (about 2000 deg/s, a gyro's usual full scale)."""
    pos_margin_m: float = 0.5
    """Position noise allowed on top of max_speed_m_s * dt."""
    angle_margin_rad: float = 0.35
    """Attitude noise allowed on top of max_rate_rad_s * dt."""
    max_ahead_s: float = 0.25
    """How far the vehicle's clock may step ahead beyond what the wall time explains."""
    max_clock_ratio: float = 50.0
    """How much faster than the wall the vehicle's clock may run (a lock-step simulator)."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise GateLimitsError(f"GateLimits.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class GateVerdict:
    """``ok`` False with ``reason`` saying which number was implausible and why."""

    ok: bool
    reason: str = ""


PASS = GateVerdict(True)


def _angle_step_rad(a: float, b: float) -> float:
    """The smallest rotation from angle ``a`` to angle ``b``, in [0, pi]."""
    d = (b - a) % TWO_PI
    return TWO_PI - d if d > math.pi else d


def check_bounds(state: VehicleState, limits: GateLimits) -> GateVerdict:
    """Finite and within the multirotor's bounds, regardless of history."""
    # Unpacked floats and plain comparisons: this runs on every state, twice per period.
    pos = state.pos_nwu_m.tolist()
    vel = state.vel_nwu_m_s.tolist()
    euler = state.euler_rad.tolist()
    rate = state.rate_flu_rad_s.tolist()
    px, py, pz = pos
    vx, vy, vz = vel
    roll, pitch, yaw = euler
    wx, wy, wz = rate
    total = state.t_s + px + py + pz + vx + vy + vz + roll + pitch + yaw + wx + wy + wz
    if not math.isfinite(total):
        return GateVerdict(False, "a number is not finite")
    bound = limits.max_abs_pos_m
    if abs(px) > bound or abs(py) > bound or abs(pz) > bound:
        return GateVerdict(False, f"position {pos} m beyond {bound:g} m")
    bound = limits.max_speed_m_s
    if abs(vx) > bound or abs(vy) > bound or abs(vz) > bound:
        return GateVerdict(False, f"velocity {vel} m/s beyond {bound:g} m/s")
    if (
        abs(roll) > ROLL_YAW_BOUND_RAD
        or abs(pitch) > PITCH_BOUND_RAD
        or abs(yaw) > ROLL_YAW_BOUND_RAD
    ):
        return GateVerdict(False, f"Euler angles {euler} rad outside roll/yaw +-pi, pitch +-pi/2")
    bound = limits.max_rate_rad_s
    if abs(wx) > bound or abs(wy) > bound or abs(wz) > bound:
        return GateVerdict(False, f"body rate {rate} rad/s beyond {bound:g} rad/s")
    return PASS


def check_step(
    previous: VehicleState,
    previous_wall_s: float,
    state: VehicleState,
    wall_s: float,
    limits: GateLimits,
) -> GateVerdict:
    """Consistent with ``previous`` (a state that passed, noticed at ``previous_wall_s``)."""
    dt = state.t_s - previous.t_s
    if dt <= 0:
        return GateVerdict(False, f"time {state.t_s:.3f} s not after {previous.t_s:.3f} s")
    wall_dt = max(0.0, wall_s - previous_wall_s)
    allowed_dt = limits.max_ahead_s + limits.max_clock_ratio * wall_dt
    if dt > allowed_dt:
        return GateVerdict(
            False,
            f"time jumped {dt:.3f} s ahead in {wall_dt:.3f} s of wall time "
            f"(at most {allowed_dt:.3f} s)",
        )
    px, py, pz = state.pos_nwu_m.tolist()
    qx, qy, qz = previous.pos_nwu_m.tolist()
    jump_m = max(abs(px - qx), abs(py - qy), abs(pz - qz))
    allowed_m = limits.max_speed_m_s * dt + limits.pos_margin_m
    if jump_m > allowed_m:
        return GateVerdict(False, f"position jumped {jump_m:.3f} m in {dt:.3f} s")
    r0, p0, y0 = previous.euler_rad.tolist()
    r1, p1, y1 = state.euler_rad.tolist()
    turn = max(_angle_step_rad(r0, r1), _angle_step_rad(p0, p1), _angle_step_rad(y0, y1))
    allowed_rad = limits.max_rate_rad_s * dt + limits.angle_margin_rad
    if turn > allowed_rad:
        return GateVerdict(False, f"attitude jumped {turn:.3f} rad in {dt:.3f} s")
    return PASS


class TelemetryGate:
    """The gate with its memory: the last state that passed (pure: no clock of its own)."""

    def __init__(self, limits: GateLimits | None = None) -> None:
        self.limits = limits or GateLimits()
        self._last: tuple[VehicleState, float] | None = None
        self.passed = 0
        self.failed = 0

    def check(self, state: VehicleState, wall_s: float) -> GateVerdict:
        """The verdict on ``state`` noticed at ``wall_s``; a state that passes is remembered."""
        verdict = check_bounds(state, self.limits)
        if verdict.ok and self._last is not None:
            verdict = check_step(self._last[0], self._last[1], state, wall_s, self.limits)
        if verdict.ok:
            self._last = (state, wall_s)
            self.passed += 1
        else:
            self.failed += 1
        return verdict

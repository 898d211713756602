"""The simulated vehicle's physics: a rigid body with four lagging rotors, drag and ground.

Pure core: numbers in, numbers out. Time advances only through :meth:`Plant.step`.

Frames: inertial NWU (x north, y west, z up, gravity -g on z), body FLU (x forward, y left,
z up). The attitude is a unit quaternion (w, x, y, z) rotating body FLU vectors into NWU.
This module is written from Newton-Euler in the body frame and does not share code with the
controller's Euler-angle model, so a sign error in one shows up against the other.

Rotation (body frame), with h = (0, 0, Im * sum(s_i * omega_i)) the rotors' angular momentum
(s_i = +1 for a ccw rotor, -1 for cw)::

    I dOmega/dt = tau - Omega x (I Omega + h) - dh/dt

tau is the sum of r_i x (0, 0, k2 omega_i^2) over the rotors (r_i from the centre of mass)
plus the yaw reaction -s_i k1 omega_i^2. The term -dh/dt is the reaction torque of the motors'
angular acceleration on the airframe; eq (1) of the paper leaves it out, the plant keeps it by
default (``motor_reaction_torque=True``) because a real airframe feels it.

Translation (inertial frame)::

    M dv/dt = R (0, 0, sum k2 omega_i^2) + R F_drag_flu - (0, 0, M g)

with F_drag_flu = -k_res * Va * |Va| per body axis (eq 8), Va the body-frame velocity of the
vehicle relative to the air (vehicle velocity minus wind, rotated into FLU).

Motors: the normalised command 0..1 maps linearly to PWM, each motor's own thrust curve gives
the steady thrust F, the target speed is sqrt(F / k2), clipped to [omega_min, omega_max] while
armed (target 0 when disarmed), and the speed follows the target through an exact first-order
lag with the vehicle's time constant (exact for a command held over the step).

Integration, fixed step dt = 1 / physics_rate_hz:
1. motor speeds by the exact lag; thrusts and torques use the step's mean of omega^2, the
   gyroscopic momentum its mean omega and the reaction torque (omega_1 - omega_0) / dt;
2. body rates by classical RK4 (Euler's equations do not involve the attitude, position or
   velocity); the attitude by the exponential map of the step's rotation vector
   dt/2 (W0 + W1) + dt^2/12 (W0 x W1), third-order accurate, renormalised;
3. velocity by explicit Euler with the attitude at mid-step, position by the trapezoid rule
   (exact for a constant acceleration, so free fall is exact).

Ground: the plane z = 0 (the centre of mass is on it when the vehicle rests; the landing gear
height is not modelled). The vehicle rests there, level at its yaw, with zero velocity and
rates (friction holds it) until the vertical component of its thrust exceeds its weight. A
descent that reaches z = 0 ends in a perfectly inelastic touchdown: no bounce, no sinking, the
vehicle settles level at its yaw; the impact speed is kept in
:attr:`Plant.last_touchdown_speed_m_s`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from companion.vehicle import MOTOR_COUNT, Vehicle

if TYPE_CHECKING:
    from sitl.wind import Wind

DEFAULT_PHYSICS_RATE_HZ = 1000.0
MAX_PHYSICS_RATE_HZ = 100_000.0


class PlantError(ValueError):
    """A bad input to the plant (a non-finite command, an impossible state or rate)."""


@dataclass
class PlantState:
    """The plant's full state.

    Attributes:
        pos_nwu_m: centre of mass position, inertial NWU, m.
        vel_nwu_m_s: centre of mass velocity, inertial NWU, m/s.
        quat_nwu_flu: unit quaternion (w, x, y, z) rotating body FLU vectors into NWU.
        rate_flu_rad_s: body angular velocity Omega in FLU, rad/s.
        omega_rad_s: rotor speeds in PX4 motor order 1..4, rad/s (always >= 0).
        on_ground: True while the vehicle rests on the ground plane.
    """

    pos_nwu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_nwu_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat_nwu_flu: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    rate_flu_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(MOTOR_COUNT))
    on_ground: bool = True


def _interp(xs: Sequence[float], ys: Sequence[float], x: float) -> float:
    """Piecewise-linear table lookup, clipped to the table's ends (as numpy.interp)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, x)
    x0 = xs[i - 1]
    y0 = ys[i - 1]
    return y0 + (ys[i] - y0) * (x - x0) / (xs[i] - x0)


def _finite_vector(value: object, size: int, name: str) -> list[float]:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PlantError(f"{name} must be {size} numbers, got {value!r}") from exc
    if arr.shape != (size,):
        raise PlantError(f"{name} must have {size} entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlantError(f"{name} must be finite, got {arr}")
    return arr.tolist()


class Plant:
    """Rigid-body quadrotor plant with a fixed physics step (see the module docstring).

    Args:
        vehicle: the truth vehicle (mass, inertia, rotors, drag, thrust curves).
        wind: wind model evaluated once per physics step at the vehicle; None for still air.
        physics_rate_hz: integration rate; one :meth:`step` advances 1 / physics_rate_hz s.
        motor_reaction_torque: include the airframe's reaction to the rotors' angular
            acceleration, -Im * sum(s_i * domega_i/dt) about body z.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        wind: Wind | None = None,
        physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ,
        *,
        motor_reaction_torque: bool = True,
    ) -> None:
        rate = float(physics_rate_hz)
        if not (math.isfinite(rate) and 0.0 < rate <= MAX_PHYSICS_RATE_HZ):
            raise PlantError(f"physics_rate_hz must be in (0, {MAX_PHYSICS_RATE_HZ}], got {rate}")
        self.vehicle = vehicle
        self.wind = wind
        self.physics_rate_hz = rate
        self.dt_s = 1.0 / rate
        self.motor_reaction_torque = bool(motor_reaction_torque)

        self._mass = float(vehicle.mass_kg)
        self._g = float(vehicle.gravity_m_s2)
        inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        inv = np.linalg.inv(inertia)
        self._I = tuple(float(v) for v in inertia.ravel())
        self._Iinv = tuple(float(v) for v in inv.ravel())
        self._k1 = float(vehicle.k1_n_m_s2)
        self._k2 = float(vehicle.k2_n_s2)
        self._Im = float(vehicle.motor_inertia_kg_m2)
        self._omega_min = float(vehicle.omega_min_rad_s)
        self._omega_max = float(vehicle.omega_max_rad_s)
        self._lag_keep = math.exp(-self.dt_s / float(vehicle.time_constant_s))
        self._pos_x = tuple(float(m.position_flu_m[0]) for m in vehicle.motors)
        self._pos_y = tuple(float(m.position_flu_m[1]) for m in vehicle.motors)
        self._spin = tuple(float(m.spin_sign) for m in vehicle.motors)
        drag = [float(v) for v in vehicle.drag_coefficient_n_s2_m2]
        self._drag = (drag[0], drag[1], drag[2])
        self._curves = tuple(
            (
                [float(v) for v in m.curve.pwm_us],
                [float(v) for v in m.curve.thrust_n],
            )
            for m in vehicle.motors
        )
        self._pwm_min = float(vehicle.pwm_min_us)
        self._pwm_span = float(vehicle.pwm_max_us - vehicle.pwm_min_us)
        self._wind_fast = getattr(wind, "step_xyz", None) if wind is not None else None
        self.reset()

    # ------------------------------------------------------------------ set-up

    def reset(
        self,
        pos_nwu_m: Sequence[float] = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        t_s: float = 0.0,
        hovering: bool = False,
        *,
        vel_nwu_m_s: Sequence[float] | None = None,
        rate_flu_rad_s: Sequence[float] | None = None,
        quat_nwu_flu: Sequence[float] | None = None,
    ) -> None:
        """Place the vehicle.

        With ``hovering=False`` the motors are stopped and the vehicle rests on the ground
        when z <= 0 (or falls from z > 0). With ``hovering=True`` it is airborne with every
        motor at its exact hover speed (:meth:`hover_omega_rad_s`). ``quat_nwu_flu``, when
        given, replaces the level attitude at ``yaw_rad``; velocity and rates default to zero.
        """
        px, py, pz = _finite_vector(pos_nwu_m, 3, "pos_nwu_m")
        if pz < 0.0:
            raise PlantError(f"pos_nwu_m z must be >= 0 (the ground is z = 0), got {pz}")
        yaw = float(yaw_rad)
        t = float(t_s)
        if not (math.isfinite(yaw) and math.isfinite(t)):
            raise PlantError(f"yaw_rad and t_s must be finite, got {yaw_rad}, {t_s}")
        if quat_nwu_flu is None:
            q = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        else:
            q = _finite_vector(quat_nwu_flu, 4, "quat_nwu_flu")
            n = math.sqrt(sum(c * c for c in q))
            if n < 1e-9:
                raise PlantError("quat_nwu_flu must not be zero")
            q = [c / n for c in q]
        vel = [0.0, 0.0, 0.0] if vel_nwu_m_s is None else _finite_vector(vel_nwu_m_s, 3, "vel")
        rate = (
            [0.0, 0.0, 0.0]
            if rate_flu_rad_s is None
            else _finite_vector(rate_flu_rad_s, 3, "rate_flu_rad_s")
        )
        omega = self.hover_omega_rad_s().tolist() if hovering else [0.0] * MOTOR_COUNT
        self._t = t
        self._p = [px, py, pz]
        self._v = vel
        self._q = q
        self._w = rate
        self._om = omega
        self._on_ground = (pz <= 0.0) and not hovering
        self._last_cmd: tuple[float, ...] | None = None
        self._last_armed: bool | None = None
        self._target = [0.0] * MOTOR_COUNT
        self._wind_v = [0.0, 0.0, 0.0]
        self.last_touchdown_speed_m_s = 0.0
        if self._on_ground:
            self._settle_on_ground()
        if self.wind is not None:
            self._wind_v = self._sample_wind()
        if self._on_ground:
            self._update_specific_force_at_rest()
        else:
            self._update_specific_force()

    def set_state(self, state: PlantState, t_s: float | None = None) -> None:
        """Replace the whole state (e.g. to start a test from a given condition)."""
        self._p = _finite_vector(state.pos_nwu_m, 3, "pos_nwu_m")
        if self._p[2] < 0.0:
            raise PlantError(f"pos_nwu_m z must be >= 0, got {self._p[2]}")
        self._v = _finite_vector(state.vel_nwu_m_s, 3, "vel_nwu_m_s")
        q = _finite_vector(state.quat_nwu_flu, 4, "quat_nwu_flu")
        n = math.sqrt(sum(c * c for c in q))
        if n < 1e-9:
            raise PlantError("quat_nwu_flu must not be zero")
        self._q = [c / n for c in q]
        self._w = _finite_vector(state.rate_flu_rad_s, 3, "rate_flu_rad_s")
        om = _finite_vector(state.omega_rad_s, MOTOR_COUNT, "omega_rad_s")
        if min(om) < 0.0:
            raise PlantError(f"omega_rad_s must be >= 0, got {om}")
        self._om = om
        self._on_ground = bool(state.on_ground)
        if t_s is not None:
            self._t = float(t_s)
        self._last_cmd = None
        if self._on_ground:
            self._settle_on_ground()
            self._update_specific_force_at_rest()
        else:
            self._update_specific_force()

    # ------------------------------------------------------------------ properties

    @property
    def t_s(self) -> float:
        """Simulated time in seconds."""
        return self._t

    @property
    def state(self) -> PlantState:
        """A copy of the current state."""
        return PlantState(
            pos_nwu_m=np.array(self._p),
            vel_nwu_m_s=np.array(self._v),
            quat_nwu_flu=np.array(self._q),
            rate_flu_rad_s=np.array(self._w),
            omega_rad_s=np.array(self._om),
            on_ground=self._on_ground,
        )

    @property
    def specific_force_flu_m_s2(self) -> np.ndarray:
        """What an ideal accelerometer at the centre of mass reads now, body FLU, m/s^2.

        The non-gravitational force per unit mass: rotor thrust plus drag in the air, the
        ground's reaction (g upwards, in body axes) at rest.
        """
        return np.array(self._sf)

    @property
    def wind_nwu_m_s(self) -> np.ndarray:
        """Wind velocity at the vehicle used by the last step, NWU m/s."""
        return np.array(self._wind_v)

    @property
    def thrust_n(self) -> np.ndarray:
        """Per-motor thrust k2 * omega_i^2 now, N, PX4 motor order."""
        k2 = self._k2
        return np.array([k2 * w * w for w in self._om])

    # ------------------------------------------------------------------ hover helpers

    def hover_thrusts_n(self) -> np.ndarray:
        """The four rotor thrusts (N) that give zero torque and a thrust equal to the weight.

        Solves eq (2)'s allocation for the truth vehicle (in thrust F_i = k2 omega_i^2):
        sum y_i F_i = 0, -sum x_i F_i = 0, -sum s_i (k1/k2) F_i = 0, sum F_i = M g.
        """
        ratio = self._k1 / self._k2
        alloc = np.array(
            [
                list(self._pos_y),
                [-x for x in self._pos_x],
                [-s * ratio for s in self._spin],
                [1.0] * MOTOR_COUNT,
            ]
        )
        thrust = np.linalg.solve(alloc, np.array([0.0, 0.0, 0.0, self._mass * self._g]))
        if np.any(thrust <= 0.0):
            raise PlantError(f"the vehicle cannot hover: allocation needs thrusts {thrust}")
        return thrust

    def hover_omega_rad_s(self) -> np.ndarray:
        """Rotor speeds (rad/s) of :meth:`hover_thrusts_n`; an error if outside the limits."""
        omega = np.sqrt(self.hover_thrusts_n() / self._k2)
        if np.any(omega < self._omega_min) or np.any(omega > self._omega_max):
            raise PlantError(f"hover speeds {omega} rad/s lie outside the motor limits")
        return omega

    def hover_command(self) -> np.ndarray:
        """Normalised motor commands 0..1 whose thrust curves give :meth:`hover_thrusts_n`."""
        thrust = self.hover_thrusts_n()
        pwm = np.array(
            [
                float(m.curve.pwm_for_thrust_us(f))
                for m, f in zip(self.vehicle.motors, thrust, strict=True)
            ]
        )
        return np.asarray(self.vehicle.normalized_from_pwm(pwm), dtype=float)

    def command_from_thrusts(self, thrust_n: Sequence[float]) -> np.ndarray:
        """Normalised commands whose steady-state thrusts are ``thrust_n`` (through each curve)."""
        values = _finite_vector(thrust_n, MOTOR_COUNT, "thrust_n")
        pwm = np.array(
            [
                float(m.curve.pwm_for_thrust_us(f))
                for m, f in zip(self.vehicle.motors, values, strict=True)
            ]
        )
        return np.asarray(self.vehicle.normalized_from_pwm(pwm), dtype=float)

    # ------------------------------------------------------------------ stepping

    def advance(self, duration_s: float, motor_command: np.ndarray, armed: bool) -> None:
        """round(duration_s * physics_rate_hz) steps with the same command."""
        duration = float(duration_s)
        if not (math.isfinite(duration) and duration >= 0.0):
            raise PlantError(f"duration_s must be finite and >= 0, got {duration_s}")
        for _ in range(round(duration * self.physics_rate_hz)):
            self.step(motor_command, armed)

    def _targets(self, cmd: tuple[float, ...], armed: bool) -> list[float]:
        if not armed:
            return [0.0] * MOTOR_COUNT
        out = []
        k2 = self._k2
        lo, hi = self._omega_min, self._omega_max
        for c, (pwm_tab, thrust_tab) in zip(cmd, self._curves, strict=True):
            if not math.isfinite(c):
                raise PlantError(f"motor_command must be finite, got {cmd}")
            c = min(max(c, 0.0), 1.0)
            f = _interp(pwm_tab, thrust_tab, self._pwm_min + c * self._pwm_span)
            w = math.sqrt(f / k2)
            out.append(min(max(w, lo), hi))
        return out

    def _sample_wind(self) -> list[float]:
        assert self.wind is not None
        if self._wind_fast is not None:
            return list(self._wind_fast(self.dt_s, self._p, self._v))
        out = self.wind.step(self.dt_s, np.array(self._p), np.array(self._v), np.array(self._q))
        return [float(out[0]), float(out[1]), float(out[2])]

    def step(self, motor_command: np.ndarray, armed: bool) -> None:
        """Advance one physics step of 1 / physics_rate_hz with this command.

        Args:
            motor_command: (4,) normalised commands 0..1 in PX4 motor order (clipped to 0..1;
                a non-finite entry raises :class:`PlantError` and changes nothing).
            armed: False spins every rotor down to 0 whatever the command.
        """
        try:
            cmd = tuple(motor_command.tolist())  # type: ignore[union-attr]
        except AttributeError:
            cmd = tuple(float(c) for c in motor_command)
        armed = bool(armed)
        if cmd != self._last_cmd or armed != self._last_armed:
            if len(cmd) != MOTOR_COUNT:
                raise PlantError(f"motor_command must have {MOTOR_COUNT} entries, got {cmd}")
            self._target = self._targets(cmd, armed)
            self._last_cmd = cmd
            self._last_armed = armed
        dt = self.dt_s

        # 1. motors: exact first-order lag towards the held target (unrolled: hot loop)
        keep = self._lag_keep
        a1, a2, a3, a4 = self._om
        t1, t2, t3, t4 = self._target
        b1 = t1 + (a1 - t1) * keep
        b2 = t2 + (a2 - t2) * keep
        b3 = t3 + (a3 - t3) * keep
        b4 = t4 + (a4 - t4) * keep
        self._om = [b1, b2, b3, b4]
        w1 = 0.5 * (a1 * a1 + b1 * b1)
        w2 = 0.5 * (a2 * a2 + b2 * b2)
        w3 = 0.5 * (a3 * a3 + b3 * b3)
        w4 = 0.5 * (a4 * a4 + b4 * b4)
        k2 = self._k2
        k1 = self._k1
        x1, x2, x3, x4 = self._pos_x
        y1, y2, y3, y4 = self._pos_y
        s1, s2, s3, s4 = self._spin
        f1, f2, f3, f4 = k2 * w1, k2 * w2, k2 * w3, k2 * w4
        thrust = f1 + f2 + f3 + f4
        tx = y1 * f1 + y2 * f2 + y3 * f3 + y4 * f4
        ty = -(x1 * f1 + x2 * f2 + x3 * f3 + x4 * f4)
        tz = -k1 * (s1 * w1 + s2 * w2 + s3 * w3 + s4 * w4)
        Im = self._Im
        hz = 0.5 * Im * (s1 * (a1 + b1) + s2 * (a2 + b2) + s3 * (a3 + b3) + s4 * (a4 + b4))
        if self.motor_reaction_torque:
            tz -= Im * (s1 * (b1 - a1) + s2 * (b2 - a2) + s3 * (b3 - a3) + s4 * (b4 - a4)) / dt

        if self.wind is not None:
            self._wind_v = self._sample_wind()

        qw, qx, qy, qz = self._q
        if self._on_ground:
            # vertical component of the thrust against the weight; friction holds the rest
            r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
            if thrust * r33 <= self._mass * self._g:
                self._t += dt
                self._update_specific_force_at_rest()
                return
            self._on_ground = False

        # 2. rotation. Body rates by RK4 (their equation does not involve the attitude), with
        # the step's constant torque and rotor momentum; stages written out because function
        # calls dominate the cost in plain Python. Attitude by the exponential map of the
        # rotation vector dt/2 (W0 + W1) + dt^2/12 (W0 x W1) (Magnus to third order for rates
        # varying linearly over the step), which keeps the quaternion on the unit sphere.
        I0, I1, I2, I3, I4, I5, I6, I7, I8 = self._I
        J0, J1, J2, J3, J4, J5, J6, J7, J8 = self._Iinv
        h2 = 0.5 * dt
        p0, q0, r0 = self._w
        p, q, r = p0, q0, r0
        lx = I0 * p + I1 * q + I2 * r
        ly = I3 * p + I4 * q + I5 * r
        lz = I6 * p + I7 * q + I8 * r + hz
        mx = tx - (q * lz - r * ly)
        my = ty - (r * lx - p * lz)
        mz = tz - (p * ly - q * lx)
        kp1 = J0 * mx + J1 * my + J2 * mz
        kq1 = J3 * mx + J4 * my + J5 * mz
        kr1 = J6 * mx + J7 * my + J8 * mz
        p, q, r = p0 + h2 * kp1, q0 + h2 * kq1, r0 + h2 * kr1
        lx = I0 * p + I1 * q + I2 * r
        ly = I3 * p + I4 * q + I5 * r
        lz = I6 * p + I7 * q + I8 * r + hz
        mx = tx - (q * lz - r * ly)
        my = ty - (r * lx - p * lz)
        mz = tz - (p * ly - q * lx)
        kp2 = J0 * mx + J1 * my + J2 * mz
        kq2 = J3 * mx + J4 * my + J5 * mz
        kr2 = J6 * mx + J7 * my + J8 * mz
        p, q, r = p0 + h2 * kp2, q0 + h2 * kq2, r0 + h2 * kr2
        lx = I0 * p + I1 * q + I2 * r
        ly = I3 * p + I4 * q + I5 * r
        lz = I6 * p + I7 * q + I8 * r + hz
        mx = tx - (q * lz - r * ly)
        my = ty - (r * lx - p * lz)
        mz = tz - (p * ly - q * lx)
        kp3 = J0 * mx + J1 * my + J2 * mz
        kq3 = J3 * mx + J4 * my + J5 * mz
        kr3 = J6 * mx + J7 * my + J8 * mz
        p, q, r = p0 + dt * kp3, q0 + dt * kq3, r0 + dt * kr3
        lx = I0 * p + I1 * q + I2 * r
        ly = I3 * p + I4 * q + I5 * r
        lz = I6 * p + I7 * q + I8 * r + hz
        mx = tx - (q * lz - r * ly)
        my = ty - (r * lx - p * lz)
        mz = tz - (p * ly - q * lx)
        s6 = dt / 6.0
        p1 = p0 + s6 * (kp1 + 2.0 * (kp2 + kp3) + J0 * mx + J1 * my + J2 * mz)
        q1 = q0 + s6 * (kq1 + 2.0 * (kq2 + kq3) + J3 * mx + J4 * my + J5 * mz)
        r1 = r0 + s6 * (kr1 + 2.0 * (kr2 + kr3) + J6 * mx + J7 * my + J8 * mz)
        self._w = [p1, q1, r1]
        c12 = dt * dt / 12.0
        ex = h2 * (p0 + p1) + c12 * (q0 * r1 - r0 * q1)
        ey = h2 * (q0 + q1) + c12 * (r0 * p1 - p0 * r1)
        ez = h2 * (r0 + r1) + c12 * (p0 * q1 - q0 * p1)
        angle = math.sqrt(ex * ex + ey * ey + ez * ez)
        if angle > 1e-12:
            half = 0.5 * angle
            dw = math.cos(half)
            k = math.sin(half) / angle
            dx, dy, dz = k * ex, k * ey, k * ez
        else:
            dw, dx, dy, dz = 1.0, 0.5 * ex, 0.5 * ey, 0.5 * ez
        # q1 = q0 (x) dq: the increment is a body-frame rotation
        nw = qw * dw - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * dw + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * dw + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * dw
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        nw *= inv
        nx *= inv
        ny *= inv
        nz *= inv
        self._q = [nw, nx, ny, nz]

        # 3. translation with the mid-step attitude (normalised mean of the two quaternions)
        mw, mx_, my_, mz_ = qw + nw, qx + nx, qy + ny, qz + nz
        inv = 1.0 / math.sqrt(mw * mw + mx_ * mx_ + my_ * my_ + mz_ * mz_)
        mw *= inv
        mx_ *= inv
        my_ *= inv
        mz_ *= inv
        r00 = 1.0 - 2.0 * (my_ * my_ + mz_ * mz_)
        r01 = 2.0 * (mx_ * my_ - mw * mz_)
        r02 = 2.0 * (mx_ * mz_ + mw * my_)
        r10 = 2.0 * (mx_ * my_ + mw * mz_)
        r11 = 1.0 - 2.0 * (mx_ * mx_ + mz_ * mz_)
        r12 = 2.0 * (my_ * mz_ - mw * mx_)
        r20 = 2.0 * (mx_ * mz_ - mw * my_)
        r21 = 2.0 * (my_ * mz_ + mw * mx_)
        r22 = 1.0 - 2.0 * (mx_ * mx_ + my_ * my_)
        vx, vy, vz = self._v
        wx, wy, wz = self._wind_v
        ax_, ay_, az_ = vx - wx, vy - wy, vz - wz
        # body-frame air-relative velocity: R^T (v - wind)
        ub = r00 * ax_ + r10 * ay_ + r20 * az_
        vb = r01 * ax_ + r11 * ay_ + r21 * az_
        wb = r02 * ax_ + r12 * ay_ + r22 * az_
        kx, ky, kz = self._drag
        fbx = -kx * ub * abs(ub)
        fby = -ky * vb * abs(vb)
        fbz = thrust - kz * wb * abs(wb)
        m_inv = 1.0 / self._mass
        self._sf = [fbx * m_inv, fby * m_inv, fbz * m_inv]
        acc_x = (r00 * fbx + r01 * fby + r02 * fbz) * m_inv
        acc_y = (r10 * fbx + r11 * fby + r12 * fbz) * m_inv
        acc_z = (r20 * fbx + r21 * fby + r22 * fbz) * m_inv - self._g
        nvx = vx + dt * acc_x
        nvy = vy + dt * acc_y
        nvz = vz + dt * acc_z
        px, py, pz = self._p
        px += 0.5 * dt * (vx + nvx)
        py += 0.5 * dt * (vy + nvy)
        pz += 0.5 * dt * (vz + nvz)
        self._t += dt
        if pz <= 0.0 and nvz <= 0.0:
            self.last_touchdown_speed_m_s = math.sqrt(nvx * nvx + nvy * nvy + nvz * nvz)
            self._p = [px, py, 0.0]
            self._on_ground = True
            self._settle_on_ground()
            self._update_specific_force_at_rest()
            return
        self._p = [px, py, pz]
        self._v = [nvx, nvy, nvz]

    # ------------------------------------------------------------------ internals

    def _settle_on_ground(self) -> None:
        """Rest on the plane: level at the current yaw, no motion (inelastic, with friction)."""
        qw, qx, qy, qz = self._q
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        self._q = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        self._p[2] = 0.0
        self._v = [0.0, 0.0, 0.0]
        self._w = [0.0, 0.0, 0.0]

    def _update_specific_force_at_rest(self) -> None:
        # level at rest: the ground pushes up with g per unit mass
        self._sf = [0.0, 0.0, self._g]

    def _update_specific_force(self) -> None:
        qw, qx, qy, qz = self._q
        r = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        air_flu = r.T @ (np.array(self._v) - np.array(self._wind_v))
        drag = -np.asarray(self._drag) * air_flu * np.abs(air_flu)
        thrust = sum(self._k2 * w * w for w in self._om)
        self._sf = ((drag + np.array([0.0, 0.0, thrust])) / self._mass).tolist()

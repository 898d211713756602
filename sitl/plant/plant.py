"""The plant: a rigid body with four lagging rotors, drag and ground, integrated together.

Pure core: numbers in, numbers out. Time advances only through :meth:`Plant.step`.

Frames: inertial NWU (x north, y west, z up, gravity -g on z), body FLU (x forward, y left,
z up). The attitude is a unit quaternion (w, x, y, z) rotating body FLU vectors into NWU.
This module is written from Newton-Euler in the body frame and does not share code with the
controller's Euler-angle model, so a sign error in one shows up against the other.

Rotation: Euler's equations with the rotors' momentum (:mod:`sitl.plant.rigid_body`); tau is
the sum of r_i x (0, 0, k2 omega_i^2) over the rotors plus the yaw reaction -s_i k1 omega_i^2
(:mod:`sitl.plant.rotors`). The term -dh/dt is the reaction torque of the motors' angular
acceleration on the airframe; eq (1) of the paper leaves it out, the plant keeps it by
default (``motor_reaction_torque=True``) because a real airframe feels it.

Translation (inertial frame), with the drag of eq (8) (:mod:`sitl.plant.drag`)::

    M dv/dt = R (0, 0, sum k2 omega_i^2) + R F_drag_flu - (0, 0, M g)

Motors (:mod:`sitl.plant.rotors`): the rotor speed follows the thrust curve's target through
an exact first-order lag with the vehicle's time constant (exact for a command held over the
step). The lag applies to the limits too: just after arming the rotors are still spinning up
towards omega_min.

Integration, fixed step dt = 1 / physics_rate_hz:
1. motor speeds by the exact lag; thrusts and torques use the step's mean of omega^2, the
   gyroscopic momentum its mean omega and the reaction torque (omega_1 - omega_0) / dt;
2. body rates by classical RK4 (Euler's equations do not involve the attitude, position or
   velocity); the attitude by the exponential map of the step's rotation vector
   dt/2 (W0 + W1) + dt^2/12 (W0 x W1), third-order accurate, renormalised;
3. velocity by explicit Euler with the attitude at mid-step, position by the trapezoid rule
   (exact for a constant acceleration, so free fall is exact).

The wind is advanced every :data:`WIND_UPDATE_PERIOD_S` (4 steps at 1 kHz) over that whole
period and held in between: its Dryden filters are discretised exactly for any step, so the
samples keep Dryden's statistics, and its correlation times are far longer than the period.

Ground: the plane z = 0 (the centre of mass is on it when the vehicle rests; the landing gear
height is not modelled). The vehicle rests there, level at its yaw, with zero velocity and
rates (friction holds it) until the vertical component of its thrust exceeds its weight. A
descent that reaches z = 0 ends in a perfectly inelastic touchdown: no bounce, no sinking, the
vehicle settles level at its yaw; the impact speed is kept in
:attr:`Plant.last_touchdown_speed_m_s`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from companion.vehicle import MOTOR_COUNT, Vehicle
from sitl.errors import PlantError
from sitl.plant.drag import air_velocity_flu_m_s, drag_force_flu_n
from sitl.plant.rigid_body import (
    level_at_yaw,
    principal_axes,
    rotation_coefficients,
    rotation_matrix,
)
from sitl.plant.rotors import (
    command_tuple,
    commands_for_thrusts,
    hover_thrusts_n,
    motor_coefficients,
    omega2_table,
    target_speeds_rad_s,
)

if TYPE_CHECKING:
    from sitl.wind import Wind

DEFAULT_PHYSICS_RATE_HZ = 1000.0
SMALL_ANGLE_SQ = 1e-4
"""Below this squared rotation per step (10 mrad) the attitude update uses series."""
MAX_PHYSICS_RATE_HZ = 100_000.0
WIND_UPDATE_PERIOD_S = 0.004
"""The wind is advanced every this many seconds (a whole number of physics steps, at least
one) and held in between. Dryden's correlation times T = L / V are >= 0.1 s at low altitude
(L >= 3 m, V <= 30 m/s), 25x this period, and its discretisation is exact for any step, so
the held samples have Dryden's variance and autocorrelation exactly; the hold only smooths
the spectrum above 125 Hz where it has no power to speak of."""


@dataclass(slots=True)
class PlantState:
    """The plant's full state (a value type: :attr:`Plant.state` makes a fresh one per call).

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
        wind: wind model evaluated at the vehicle every :data:`WIND_UPDATE_PERIOD_S` (over
            that whole period, held in between); None for still air.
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
        self._motor_reaction_torque = bool(motor_reaction_torque)

        self._mass = float(vehicle.mass_kg)
        self._m_inv = 1.0 / self._mass
        self._g = float(vehicle.gravity_m_s2)
        self._weight = self._mass * self._g
        self._dt2_12 = self.dt_s * self.dt_s / 12.0
        self._P, self._D = principal_axes(vehicle.inertia_kg_m2)
        self._k2 = float(vehicle.k2_n_s2)
        self._omega_min = float(vehicle.omega_min_rad_s)
        self._omega_max = float(vehicle.omega_max_rad_s)
        self._lag_keep = math.exp(-self.dt_s / float(vehicle.time_constant_s))
        motor_coef = motor_coefficients(
            vehicle, self.dt_s, motor_reaction_torque=self._motor_reaction_torque
        )
        drag = [float(v) for v in vehicle.drag_coefficient_n_s2_m2]
        self._drag = (drag[0], drag[1], drag[2])
        pwm_min = float(vehicle.pwm_min_us)
        pwm_span = float(vehicle.pwm_max_us - vehicle.pwm_min_us)
        self._omega2_tables = tuple(
            omega2_table(m.curve, pwm_min, pwm_span, self._k2) for m in vehicle.motors
        )
        dt = self.dt_s
        self._consts = (
            dt,
            0.5 * dt,
            dt / 6.0,
            self._dt2_12,
            self._lag_keep,
            self._g,
            self._weight,
            self._m_inv,
            *self._drag,
            # the coefficients of omega^2 halved: the loop sums a^2 + b^2, not their mean
            # (a power of two, so bit for bit the same products)
            *(0.5 * c for c in motor_coef[:13]),
            *motor_coef[13:],
            *self._P,
            *rotation_coefficients(self._P, self._D, dt),
        )
        # the wind's plain-float entry point when it has one (sitl.wind.Wind does)
        self._wind_fast = getattr(wind, "unchecked_step", None) if wind is not None else None
        self._wind_every = max(1, round(WIND_UPDATE_PERIOD_S * rate))
        self._wind_phase = 0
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
        self._set_rate(rate)
        self._om = omega
        self._on_ground = (pz <= 0.0) and not hovering
        self._last_cmd: tuple[float, ...] | None = None
        self._last_armed: bool | None = None
        self._target = [0.0] * MOTOR_COUNT
        self._wind_v: Sequence[float] = (0.0, 0.0, 0.0)
        self._wind_phase = 0
        self.last_touchdown_speed_m_s = 0.0
        if self._on_ground:
            self._settle_on_ground()
        mean = getattr(self.wind, "mean_nwu_m_s", None)
        if mean is not None:
            # until the first step: the mean wind here (the turbulence advances only in steps)
            self._wind_v = tuple(float(c) for c in mean(self._p))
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
        self._set_rate(_finite_vector(state.rate_flu_rad_s, 3, "rate_flu_rad_s"))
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
    def motor_reaction_torque(self) -> bool:
        """Whether the airframe feels the rotors' acceleration (fixed at construction)."""
        return self._motor_reaction_torque

    @property
    def t_s(self) -> float:
        """Simulated time in seconds."""
        return self._t

    @property
    def state(self) -> PlantState:
        """A copy of the current state."""
        # one array for all, then views: far cheaper than five small arrays
        flat = np.array([*self._p, *self._v, *self._q, *self._w, *self._om])
        return PlantState(
            flat[0:3], flat[3:6], flat[6:10], flat[10:13], flat[13:17], self._on_ground
        )

    @property
    def specific_force_flu_m_s2(self) -> np.ndarray:
        """What an ideal accelerometer at the centre of mass reads now, body FLU, m/s^2.

        The non-gravitational force per unit mass: rotor thrust plus drag in the air, the
        ground's reaction (g upwards, in body axes) at rest.
        """
        return np.array(self._sf)

    def measurement_inputs(self) -> tuple[float, ...]:
        """(t_s, rate_flu(3), specific_force_flu(3), pos_nwu(3), vel_nwu(3), quat(4)) as floats.

        What :class:`sitl.sensors.Sensors` reads, without building arrays (a hot path).
        """
        return (self._t, *self._w, *self._sf, *self._p, *self._v, *self._q)

    @property
    def wind_nwu_m_s(self) -> np.ndarray:
        """Wind velocity at the vehicle used by the last step, NWU m/s."""
        return np.array(self._wind_v)

    @property
    def omega_rad_s(self) -> list[float]:
        """Rotor speeds now, rad/s, PX4 motor order (plain floats: what ESC telemetry reads)."""
        return list(self._om)

    @property
    def thrust_n(self) -> np.ndarray:
        """Per-motor thrust k2 * omega_i^2 now, N, PX4 motor order."""
        k2 = self._k2
        return np.array([k2 * w * w for w in self._om])

    # ------------------------------------------------------------------ hover helpers

    def hover_thrusts_n(self) -> np.ndarray:
        """The four rotor thrusts (N) of eq (2)'s allocation for hover (see
        :func:`sitl.plant.rotors.hover_thrusts_n`)."""
        return hover_thrusts_n(self.vehicle)

    def hover_omega_rad_s(self) -> np.ndarray:
        """Rotor speeds (rad/s) of :meth:`hover_thrusts_n`; an error if outside the limits."""
        omega = np.sqrt(self.hover_thrusts_n() / self._k2)
        if np.any(omega < self._omega_min) or np.any(omega > self._omega_max):
            raise PlantError(f"hover speeds {omega} rad/s lie outside the motor limits")
        return omega

    def hover_command(self) -> np.ndarray:
        """Normalised motor commands 0..1 whose thrust curves give :meth:`hover_thrusts_n`."""
        return commands_for_thrusts(self.vehicle, self.hover_thrusts_n())

    def command_from_thrusts(self, thrust_n: Sequence[float]) -> np.ndarray:
        """Normalised commands whose steady-state thrusts are ``thrust_n`` (through each curve)."""
        return commands_for_thrusts(self.vehicle, _finite_vector(thrust_n, MOTOR_COUNT, "thrust_n"))

    # ------------------------------------------------------------------ stepping

    def advance(self, duration_s: float, motor_command: np.ndarray, armed: bool) -> None:
        """round(duration_s * physics_rate_hz) steps with the same command."""
        duration = float(duration_s)
        if not (math.isfinite(duration) and duration >= 0.0):
            raise PlantError(f"duration_s must be finite and >= 0, got {duration_s}")
        n = round(duration * self.physics_rate_hz)
        if n > 0:
            self._set_command(motor_command, armed)
            self._integrate(n)

    def advance_steps(self, n_steps: int, motor_command: Sequence[float], armed: bool) -> None:
        """``n_steps`` physics steps with the same command: ``n_steps`` calls of :meth:`step`
        to the last bit, without the per-call overhead (the lock-step server's path)."""
        n = int(n_steps)
        if n < 0:
            raise PlantError(f"n_steps must be >= 0, got {n_steps}")
        if n > 0:
            self._set_command(motor_command, armed)
            self._integrate(n)

    def step(self, motor_command: np.ndarray, armed: bool) -> None:
        """Advance one physics step of 1 / physics_rate_hz with this command.

        Args:
            motor_command: (4,) normalised commands 0..1 in PX4 motor order (clipped to 0..1;
                a non-finite entry raises :class:`PlantError` and changes nothing).
            armed: False spins every rotor down to 0 whatever the command.
        """
        self._set_command(motor_command, armed)
        self._integrate(1)

    def _set_command(self, motor_command: np.ndarray | Sequence[float], armed: bool) -> None:
        cmd = command_tuple(motor_command)
        if cmd != self._last_cmd or armed != self._last_armed:
            if len(cmd) != MOTOR_COUNT:
                raise PlantError(f"motor_command must have {MOTOR_COUNT} entries, got {cmd}")
            self._target = self._targets(cmd, bool(armed))
            self._last_cmd = cmd
            self._last_armed = armed

    def _targets(self, cmd: tuple[float, ...], armed: bool) -> list[float]:
        """Steady-state rotor speeds for a command (all 0 when disarmed)."""
        if not armed:
            return [0.0] * MOTOR_COUNT
        return target_speeds_rad_s(cmd, self._omega2_tables, self._omega_min, self._omega_max)

    def _integrate(self, n_steps: int) -> None:
        """``n_steps`` physics steps with the held motor targets (the simulator's hot loop).

        Plain floats in local variables, no calls but the wind's, the arithmetic written out:
        numpy on 3-vectors and Python function calls cost far more than the maths here.
        """
        (
            dt, h2, _s6, c12, keep, g, weight, m_inv, kx, ky, kz,
            k2,
            cx1, cx2, cx3, cx4,
            cy1, cy2, cy3, cy4,
            cz1, cz2, cz3, cz4,
            ch1, ch2, ch3, ch4,
            cr1, cr2, cr3, cr4,
            P0, P1, P2, P3, P4, P5, P6, P7, P8,
            mu0, mu1, mu2, mv0, mv1, mv2, ms0, ms1, ms2,
            au, av, as_,
            bu, cu, bv, cv, bs, cs,
            third,
        ) = self._consts  # fmt: skip
        t1, t2, t3, t4 = self._target
        nkx, nky = -kx, -ky
        sqrt, cos, sin = math.sqrt, math.cos, math.sin
        wind_fast = self._wind_fast
        wind_slow = self.wind if wind_fast is None else None
        wx, wy, wz = self._wind_v
        wind_every = self._wind_every
        wind_dt = dt * wind_every
        wind_phase = self._wind_phase

        a1, a2, a3, a4 = self._om
        p0, q0, r0 = self._w
        u0, v0, s0 = self._wp
        qw, qx, qy, qz = self._q
        px, py, pz = self._p
        vx, vy, vz = self._v
        sfx, sfy, sfz = self._sf
        t = self._t
        on_ground = self._on_ground
        touchdown = -1.0

        for _ in range(n_steps):
            t += dt
            # 1. motors: exact first-order lag towards the held target
            b1 = t1 + (a1 - t1) * keep
            b2 = t2 + (a2 - t2) * keep
            b3 = t3 + (a3 - t3) * keep
            b4 = t4 + (a4 - t4) * keep
            # twice the step's mean omega^2 (the coefficients are halved to match)
            w1 = a1 * a1 + b1 * b1
            w2 = a2 * a2 + b2 * b2
            w3 = a3 * a3 + b3 * b3
            w4 = a4 * a4 + b4 * b4
            thrust = k2 * (w1 + w2 + w3 + w4)
            tx = cx1 * w1 + cx2 * w2 + cx3 * w3 + cx4 * w4
            ty = cy1 * w1 + cy2 * w2 + cy3 * w3 + cy4 * w4
            tz = (
                cz1 * w1
                + cz2 * w2
                + cz3 * w3
                + cz4 * w4
                + cr1 * (b1 - a1)
                + cr2 * (b2 - a2)
                + cr3 * (b3 - a3)
                + cr4 * (b4 - a4)
            )
            hz = ch1 * (a1 + b1) + ch2 * (a2 + b2) + ch3 * (a3 + b3) + ch4 * (a4 + b4)
            a1, a2, a3, a4 = b1, b2, b3, b4

            if wind_phase:
                wind_phase -= 1
            elif wind_fast is not None:
                # the wind for the next wind_every steps, advanced over all of them at once
                wx, wy, wz = wind_fast((wind_dt, pz, vx, vy, vz))
                wind_phase = wind_every - 1
            elif wind_slow is not None:
                out = wind_slow.step(
                    wind_dt,
                    np.array([px, py, pz]),
                    np.array([vx, vy, vz]),
                    np.array([qw, qx, qy, qz]),
                )
                wx, wy, wz = float(out[0]), float(out[1]), float(out[2])
                wind_phase = wind_every - 1

            if on_ground:
                # vertical component of the thrust against the weight; friction holds the rest
                if thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) <= weight:
                    sfx, sfy, sfz = 0.0, 0.0, g
                    continue
                on_ground = False

            # 2. rotation. Euler's equations by RK4 in the principal axes of inertia
            # (I = P D P^T, a stage costs a third of the full-tensor form); they involve
            # neither attitude nor position, and torque and rotor momentum are held over the
            # step. The principal-axis rates are the integrated copy (converting back and
            # forth every step would drift by the rounding of P).
            # K = dt/2 * dOmega'/dt, the torque and the rotor momentum held over the step
            mu = mu0 * tx + mu1 * ty + mu2 * tz
            mv = mv0 * tx + mv1 * ty + mv2 * tz
            ms = ms0 * tx + ms1 * ty + ms2 * tz
            bhu, chu, bhv, chv, bhs, chs = bu * hz, cu * hz, bv * hz, cv * hz, bs * hz, cs * hz
            ku1 = mu + v0 * (au * s0 + bhu) + chu * s0
            kv1 = mv + s0 * (av * u0 + bhv) + chv * u0
            ks1 = ms + u0 * (as_ * v0 + bhs) + chs * v0
            u, v, s = u0 + ku1, v0 + kv1, s0 + ks1
            ku2 = mu + v * (au * s + bhu) + chu * s
            kv2 = mv + s * (av * u + bhv) + chv * u
            ks2 = ms + u * (as_ * v + bhs) + chs * v
            u, v, s = u0 + ku2, v0 + kv2, s0 + ks2
            ku3 = mu + v * (au * s + bhu) + chu * s
            kv3 = mv + s * (av * u + bhv) + chv * u
            ks3 = ms + u * (as_ * v + bhs) + chs * v
            u, v, s = u0 + (ku3 + ku3), v0 + (kv3 + kv3), s0 + (ks3 + ks3)
            u1 = u0 + third * (ku1 + 2.0 * (ku2 + ku3) + mu + v * (au * s + bhu) + chu * s)
            v1 = v0 + third * (kv1 + 2.0 * (kv2 + kv3) + mv + s * (av * u + bhv) + chv * u)
            s1 = s0 + third * (ks1 + 2.0 * (ks2 + ks3) + ms + u * (as_ * v + bhs) + chs * v)
            u0, v0, s0 = u1, v1, s1
            p1 = P0 * u1 + P1 * v1 + P2 * s1
            q1 = P3 * u1 + P4 * v1 + P5 * s1
            r1 = P6 * u1 + P7 * v1 + P8 * s1
            # attitude: exponential map of the rotation vector dt/2 (W0 + W1) + dt^2/12 (W0 x W1)
            # (Magnus to third order for rates varying linearly over the step)
            ex = h2 * (p0 + p1) + c12 * (q0 * r1 - r0 * q1)
            ey = h2 * (q0 + q1) + c12 * (r0 * p1 - p0 * r1)
            ez = h2 * (r0 + r1) + c12 * (p0 * q1 - q0 * p1)
            p0, q0, r0 = p1, q1, r1
            sq = ex * ex + ey * ey + ez * ez
            if sq < SMALL_ANGLE_SQ:
                # cos(a/2) and sin(a/2)/a by their series: exact to rounding below 10 mrad
                dw = 1.0 - sq * (0.125 - sq / 384.0)
                k = 0.5 - sq * (1.0 / 48.0 - sq / 3840.0)
            else:
                angle = sqrt(sq)
                dw = cos(0.5 * angle)
                k = sin(0.5 * angle) / angle
            dx, dy, dz = k * ex, k * ey, k * ez
            # q1 = q0 (x) dq: the increment is a body-frame rotation
            nw = qw * dw - qx * dx - qy * dy - qz * dz
            nx = qw * dx + qx * dw + qy * dz - qz * dy
            ny = qw * dy - qx * dz + qy * dw + qz * dx
            nz = qw * dz + qx * dy - qy * dx + qz * dw
            # the product of unit quaternions is unit to rounding: one Newton step of
            # 1/sqrt(n) about 1 renormalises it to rounding
            k = 1.5 - 0.5 * (nw * nw + nx * nx + ny * ny + nz * nz)
            nw *= k
            nx *= k
            ny *= k
            nz *= k

            # 3. translation with the mid-step attitude (the mean of the two quaternions; the
            # rotation-matrix formula below is scaled for a non-unit quaternion)
            mw, mx, my, mz = qw + nw, qx + nx, qy + ny, qz + nz
            qw, qx, qy, qz = nw, nx, ny, nz
            k = 2.0 / (mw * mw + mx * mx + my * my + mz * mz)
            # (k * a) * b, as k * a * b evaluates: the same products with 5 fewer multiplications
            kmx, kmy, kmz, kmw = k * mx, k * my, k * mz, k * mw
            xx, yy, zz = kmx * mx, kmy * my, kmz * mz
            xy, xz, yz = kmx * my, kmx * mz, kmy * mz
            xw, yw, zw = kmw * mx, kmw * my, kmw * mz
            r00 = 1.0 - yy - zz
            r01 = xy - zw
            r02 = xz + yw
            r10 = xy + zw
            r11 = 1.0 - xx - zz
            r12 = yz - xw
            r20 = xz - yw
            r21 = yz + xw
            r22 = 1.0 - xx - yy
            ax, ay, az = vx - wx, vy - wy, vz - wz
            # body-frame air-relative velocity R^T (v - wind), drag -k Va |Va| per body axis
            ub = r00 * ax + r10 * ay + r20 * az
            vb = r01 * ax + r11 * ay + r21 * az
            wb = r02 * ax + r12 * ay + r22 * az
            sfx = nkx * ub * (ub if ub > 0.0 else -ub) * m_inv
            sfy = nky * vb * (vb if vb > 0.0 else -vb) * m_inv
            sfz = (thrust - kz * wb * (wb if wb > 0.0 else -wb)) * m_inv
            nvx = vx + dt * (r00 * sfx + r01 * sfy + r02 * sfz)
            nvy = vy + dt * (r10 * sfx + r11 * sfy + r12 * sfz)
            nvz = vz + dt * (r20 * sfx + r21 * sfy + r22 * sfz - g)
            px += h2 * (vx + nvx)
            py += h2 * (vy + nvy)
            pz += h2 * (vz + nvz)
            vx, vy, vz = nvx, nvy, nvz
            if pz <= 0.0 and vz <= 0.0:
                # touchdown: perfectly inelastic, settles level at its yaw
                touchdown = sqrt(vx * vx + vy * vy + vz * vz)
                yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                qw, qx, qy, qz = cos(0.5 * yaw), 0.0, 0.0, sin(0.5 * yaw)
                pz = vx = vy = vz = 0.0
                p0 = q0 = r0 = u0 = v0 = s0 = 0.0
                sfx, sfy, sfz = 0.0, 0.0, g
                on_ground = True

        self._om = [a1, a2, a3, a4]
        self._w = [p0, q0, r0]
        self._wp = [u0, v0, s0]
        self._q = [qw, qx, qy, qz]
        self._p = [px, py, pz]
        self._v = [vx, vy, vz]
        self._sf = [sfx, sfy, sfz]
        self._wind_v = (wx, wy, wz)
        self._wind_phase = wind_phase
        self._t = t
        self._on_ground = on_ground
        if touchdown >= 0.0:
            self.last_touchdown_speed_m_s = touchdown

    # ------------------------------------------------------------------ internals

    def _set_rate(self, rate_flu_rad_s: list[float]) -> None:
        p, q, r = rate_flu_rad_s
        P0, P1, P2, P3, P4, P5, P6, P7, P8 = self._P
        self._w = [p, q, r]
        self._wp = [P0 * p + P3 * q + P6 * r, P1 * p + P4 * q + P7 * r, P2 * p + P5 * q + P8 * r]

    def _settle_on_ground(self) -> None:
        """Rest on the plane: level at the current yaw, no motion (inelastic, with friction)."""
        self._q = level_at_yaw(self._q)
        self._p[2] = 0.0
        self._v = [0.0, 0.0, 0.0]
        self._set_rate([0.0, 0.0, 0.0])

    def _update_specific_force_at_rest(self) -> None:
        # level at rest: the ground pushes up with g per unit mass
        self._sf = [0.0, 0.0, self._g]

    def _update_specific_force(self) -> None:
        air_flu = air_velocity_flu_m_s(rotation_matrix(self._q), self._v, self._wind_v)
        drag = drag_force_flu_n(air_flu, self._drag)
        thrust = sum(self._k2 * w * w for w in self._om)
        self._sf = ((drag + np.array([0.0, 0.0, thrust])) / self._mass).tolist()

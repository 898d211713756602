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
from sitl.plant.integrator import integrate, step_constants
from sitl.plant.rigid_body import (
    level_at_yaw,
    principal_axes,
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
        self._g = float(vehicle.gravity_m_s2)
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
        self._consts = step_constants(
            self.dt_s, self._lag_keep, self._g, self._mass, self._drag, motor_coef, self._P, self._D
        )
        # the wind's plain-float entry point, None in still air
        self._wind_fast = None if wind is None else wind.unchecked_step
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
        if self.wind is not None:
            # until the first step: the mean wind here (the turbulence advances only in steps)
            self._wind_v = tuple(float(c) for c in self.wind.mean_nwu_m_s(self._p))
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

    # ------------------------------------------------------------------ stepping

    def advance(self, duration_s: float, motor_command: np.ndarray, armed: bool) -> None:
        """round(duration_s * physics_rate_hz) steps with the same command."""
        duration = float(duration_s)
        if not (math.isfinite(duration) and duration >= 0.0):
            raise PlantError(f"duration_s must be finite and >= 0, got {duration_s}")
        n = round(duration * self.physics_rate_hz)
        if n > 0:
            self._set_command(motor_command, armed)
            integrate(self, n)

    def advance_steps(self, n_steps: int, motor_command: Sequence[float], armed: bool) -> None:
        """``n_steps`` physics steps with the same command: ``n_steps`` calls of :meth:`step`
        to the last bit, without the per-call overhead (the lock-step server's path)."""
        n = int(n_steps)
        if n < 0:
            raise PlantError(f"n_steps must be >= 0, got {n_steps}")
        if n > 0:
            self._set_command(motor_command, armed)
            integrate(self, n)

    def step(self, motor_command: np.ndarray, armed: bool) -> None:
        """Advance one physics step of 1 / physics_rate_hz with this command.

        Args:
            motor_command: (4,) normalised commands 0..1 in PX4 motor order (clipped to 0..1;
                a non-finite entry raises :class:`PlantError` and changes nothing).
            armed: False spins every rotor down to 0 whatever the command.
        """
        self._set_command(motor_command, armed)
        integrate(self, 1)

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

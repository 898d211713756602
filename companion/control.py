"""What passes between trajectory, controllers and the output paths, in the paper's frames.

The per-period value types (:class:`TrajectoryPoint`, :class:`ControlOutput`,
:class:`companion.state.VehicleState`) are ``__slots__`` classes, never changed after
construction, the first two with one documented fast constructor for the control period
(:meth:`TrajectoryPoint.from_flat`, :meth:`ControlOutput.from_floats`).

The protocols say what a controller offers: every controller (inverse dynamics, state
feedback, their adaptive variants, one plugged in by name) implements :class:`Controller`,
which is all the MAVLink runtime and the in-process harness use of it; the adaptive wrapper
(:class:`AdaptiveControl`) needs of the law it wraps :class:`ControlLaw`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from companion.state import VehicleState
from companion.vehicle import Vehicle

if TYPE_CHECKING:
    from companion.identification import Identifier
    from companion.model import Allocation


class TrajectoryPoint:
    """The reference at time ``t_s``: centre of mass in NWU and yaw, with derivatives.

    A value type: never changed after construction. The five vectors are held as one array,
    :attr:`flat_nwu` (position, velocity, acceleration, jerk and snap, 15 floats), which
    the control laws read in one conversion; each vector is a view of it, made when first
    read. Built from the vectors (copied into it) or, on the hot path, by :meth:`from_flat`.

    Attributes:
        t_s: time since the trajectory's start, s.
        pos_nwu_m, vel_nwu_m_s, acc_nwu_m_s2, jerk_nwu_m_s3, snap_nwu_m_s4: (3,) each.
        yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2: the heading psi_tr and its derivatives.
        flat_nwu: (15,) the five vectors in that order.
    """

    __slots__ = ("_views", "flat_nwu", "t_s", "yaw_acc_rad_s2", "yaw_rad", "yaw_rate_rad_s")

    def __init__(
        self,
        t_s: float,
        pos_nwu_m: Any,
        vel_nwu_m_s: Any,
        acc_nwu_m_s2: Any,
        jerk_nwu_m_s3: Any,
        snap_nwu_m_s4: Any,
        yaw_rad: float,
        yaw_rate_rad_s: float,
        yaw_acc_rad_s2: float,
    ) -> None:
        self.t_s = t_s
        self.flat_nwu = np.concatenate(
            [
                np.asarray(v, dtype=float).reshape(3)
                for v in (pos_nwu_m, vel_nwu_m_s, acc_nwu_m_s2, jerk_nwu_m_s3, snap_nwu_m_s4)
            ]
        )
        self.yaw_rad = yaw_rad
        self.yaw_rate_rad_s = yaw_rate_rad_s
        self.yaw_acc_rad_s2 = yaw_acc_rad_s2
        self._views: tuple[np.ndarray, ...] | None = None

    @classmethod
    def from_flat(
        cls,
        t_s: float,
        flat_nwu: np.ndarray,
        yaw_rad: float,
        yaw_rate_rad_s: float,
        yaw_acc_rad_s2: float,
    ) -> TrajectoryPoint:
        """The point whose :attr:`flat_nwu` is ``flat_nwu`` (15 floats, shared, not copied).

        The one fast constructor (the trajectories sample a point every control period).
        """
        out = object.__new__(cls)
        out.t_s = t_s
        out.flat_nwu = flat_nwu
        out.yaw_rad = yaw_rad
        out.yaw_rate_rad_s = yaw_rate_rad_s
        out.yaw_acc_rad_s2 = yaw_acc_rad_s2
        out._views = None
        return out

    def _vectors(self) -> tuple[np.ndarray, ...]:
        views = self._views
        if views is None:
            f = self.flat_nwu
            views = self._views = (f[0:3], f[3:6], f[6:9], f[9:12], f[12:15])
        return views

    @property
    def pos_nwu_m(self) -> np.ndarray:
        """(3,) position, NWU m."""
        return self._vectors()[0]

    @property
    def vel_nwu_m_s(self) -> np.ndarray:
        """(3,) velocity, NWU m/s."""
        return self._vectors()[1]

    @property
    def acc_nwu_m_s2(self) -> np.ndarray:
        """(3,) acceleration, NWU m/s^2."""
        return self._vectors()[2]

    @property
    def jerk_nwu_m_s3(self) -> np.ndarray:
        """(3,) jerk, NWU m/s^3."""
        return self._vectors()[3]

    @property
    def snap_nwu_m_s4(self) -> np.ndarray:
        """(3,) snap, NWU m/s^4."""
        return self._vectors()[4]

    def at_time(self, t_s: float) -> TrajectoryPoint:
        """The same point stamped ``t_s`` (its array shared)."""
        return TrajectoryPoint.from_flat(
            t_s, self.flat_nwu, self.yaw_rad, self.yaw_rate_rad_s, self.yaw_acc_rad_s2
        )

    def with_yaw(self, yaw_rad: float) -> TrajectoryPoint:
        """The same point with the heading ``yaw_rad`` (its array shared)."""
        return TrajectoryPoint.from_flat(
            self.t_s, self.flat_nwu, yaw_rad, self.yaw_rate_rad_s, self.yaw_acc_rad_s2
        )

    def __repr__(self) -> str:
        return (
            f"TrajectoryPoint(t_s={self.t_s!r}, flat_nwu={self.flat_nwu!r}, "
            f"yaw_rad={self.yaw_rad!r}, yaw_rate_rad_s={self.yaw_rate_rad_s!r}, "
            f"yaw_acc_rad_s2={self.yaw_acc_rad_s2!r})"
        )


def wrap_angle_rad(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Trajectory(Protocol):
    """A reference trajectory, sampled at any time (seconds since its start)."""

    duration_s: float

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference at ``t_s``."""
        ...


@dataclass(frozen=True)
class ParameterEstimate:
    """A controller's current belief about the rigid body.

    Attributes:
        mass_kg: mass.
        inertia_kg_m2: 3x3 inertia tensor about the CoM, FLU.
        covariance: the identifier's P matrix (7x7, order Ix, Ixy, Ixz, Iy, Iyz, Iz, M),
            or None for a non-adaptive controller.
        healthy: False once the identifier has been frozen by a guard (wind-up, divergence,
            a non-physical estimate); the controller then flies on its last good belief.
        com_offset_xy_flu_m: the identified offset (x, y, body FLU, m) of the centre of mass
            from the one the nominal motor positions are measured from, or None.
        yaw_torque_per_thrust_m: an identified yaw torque proportional to the thrust
            (N m per N: a thrust mismatch between the motors), or None.
        k1_n_m_s2: the identified yaw torque coefficient k1, or None.
    """

    mass_kg: float
    inertia_kg_m2: np.ndarray
    covariance: np.ndarray | None = None
    healthy: bool = True
    com_offset_xy_flu_m: tuple[float, float] | None = None
    yaw_torque_per_thrust_m: float | None = None
    k1_n_m_s2: float | None = None


def _saturation_flags() -> dict[tuple[bool, ...], np.ndarray]:
    flags = {}
    for k in range(16):
        key = tuple(bool(k >> i & 1) for i in range(4))
        arr = np.array(key)
        arr.setflags(write=False)
        flags[key] = arr
    return flags


_SATURATION_FLAGS = _saturation_flags()
"""The 16 possible (4,) saturation flag arrays, read-only, shared by every output."""
_NO_FLAGS = (False, False, False, False)
_array = np.array

SATURATION_AXES = ("roll", "pitch", "yaw", "thrust")
"""The axes of the wrench (U1, U2, U3, U0) in :attr:`ControlOutput.saturated_axes` order."""


class ControlOutput:
    """One control update's result.

    A value type: never changed after construction. The control laws build it each period
    with the fast constructor :meth:`from_floats`, which keeps the numbers as plain floats
    and makes each vector's array when it is first read (most consumers read one or two).

    Attributes:
        t_s: the state's time the output answers.
        torque_flu_n_m: (U1, U2, U3) the motors give after saturation, body FLU.
        thrust_n: U0, collective thrust the motors give after saturation.
        motor_thrust_n: (4,) thrust each motor must give, PX4 quad-X order.
        saturated: (4,) True where a motor was clipped at its speed limit.
        attitude_target_nwu_flu: (4,) desired attitude quaternion (w, x, y, z) of FLU in
            NWU, for the attitude path.
        rate_target_flu_rad_s: (3,) desired body rates, feed-forward for the attitude path.
        saturated_axes: (4,) True for an axis of :data:`SATURATION_AXES` (roll, pitch, yaw
            torque, collective thrust) the motors could not deliver as requested.
        floats: the 14 numbers of the four vectors, in that order (torque, motor thrusts,
            attitude target, rate target), as plain floats.
    """

    __slots__ = (
        "_attitude", "_motor", "_rate", "_torque", "floats", "saturated", "saturated_axes",
        "t_s", "thrust_n",
    )  # fmt: skip

    def __init__(
        self,
        t_s: float,
        torque_flu_n_m: Any,
        thrust_n: float,
        motor_thrust_n: Any,
        saturated: Any,
        attitude_target_nwu_flu: Any,
        rate_target_flu_rad_s: Any,
        saturated_axes: Any = None,
    ) -> None:
        self.t_s = t_s
        self.thrust_n = thrust_n
        self._torque = np.asarray(torque_flu_n_m, dtype=float)
        self._motor = np.asarray(motor_thrust_n, dtype=float)
        self._attitude = np.asarray(attitude_target_nwu_flu, dtype=float)
        self._rate = np.asarray(rate_target_flu_rad_s, dtype=float)
        self.floats = (
            *self._torque.tolist(), *self._motor.tolist(), *self._attitude.tolist(),
            *self._rate.tolist(),
        )  # fmt: skip
        self.saturated = np.asarray(saturated, dtype=bool)
        self.saturated_axes = (
            _SATURATION_FLAGS[_NO_FLAGS]
            if saturated_axes is None
            else np.asarray(saturated_axes, dtype=bool)
        )

    @classmethod
    def from_floats(
        cls,
        t_s: float,
        floats: tuple[float, ...],
        thrust_n: float,
        saturated: tuple[bool, bool, bool, bool],
        saturated_axes: tuple[bool, bool, bool, bool] = _NO_FLAGS,
    ) -> ControlOutput:
        """The output from plain floats, as the control laws build it each period.

        ``floats`` is (U1, U2, U3, the four motor thrusts, the attitude quaternion, the
        three body rates): 14 floats in the order of the fields. The one fast constructor:
        no array is made until a vector is read, and the flags are shared read-only arrays
        (one of 16).
        """
        out = object.__new__(cls)
        out.t_s = t_s
        out.floats = floats
        out.thrust_n = thrust_n
        out.saturated = _SATURATION_FLAGS[saturated]
        out.saturated_axes = _SATURATION_FLAGS[saturated_axes]
        out._torque = out._motor = out._attitude = out._rate = None
        return out

    @property
    def torque_flu_n_m(self) -> np.ndarray:
        """(U1, U2, U3) the motors give after saturation, body FLU, N m."""
        v = self._torque
        if v is None:
            v = self._torque = _array(self.floats[0:3])
        return v

    @property
    def motor_thrust_n(self) -> np.ndarray:
        """(4,) thrust each motor must give, PX4 quad-X order, N."""
        v = self._motor
        if v is None:
            v = self._motor = _array(self.floats[3:7])
        return v

    @property
    def attitude_target_nwu_flu(self) -> np.ndarray:
        """(4,) desired attitude quaternion (w, x, y, z) of FLU in NWU."""
        v = self._attitude
        if v is None:
            v = self._attitude = _array(self.floats[7:11])
        return v

    @property
    def rate_target_flu_rad_s(self) -> np.ndarray:
        """(3,) desired body rates, FLU rad/s."""
        v = self._rate
        if v is None:
            v = self._rate = _array(self.floats[11:14])
        return v

    def __repr__(self) -> str:
        return (
            f"ControlOutput(t_s={self.t_s!r}, torque_flu_n_m={self.torque_flu_n_m!r}, "
            f"thrust_n={self.thrust_n!r}, motor_thrust_n={self.motor_thrust_n!r}, "
            f"saturated={self.saturated!r}, "
            f"attitude_target_nwu_flu={self.attitude_target_nwu_flu!r}, "
            f"rate_target_flu_rad_s={self.rate_target_flu_rad_s!r}, "
            f"saturated_axes={self.saturated_axes!r})"
        )


class Controller(Protocol):
    """A trajectory-tracking control law with its (possibly adaptive) parameter belief:
    everything the MAVLink runtime and the in-process harness use of a controller (and what
    a controller plugged in with ``companion fly --controller module:factory`` offers)."""

    identifier: Identifier | None
    """The on-line identifier the controller flies with; None for fixed parameters."""

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Compute the command for ``state`` against the reference ``ref``."""
        ...

    def estimate(self) -> ParameterEstimate:
        """The belief about mass and inertia the controller flies on now."""
        ...

    def identified(self) -> ParameterEstimate:
        """The identifier's last good estimate, which may not be flown yet (the belief flown,
        :meth:`estimate`, without an identifier)."""
        ...


class AdaptiveControl(Controller, Protocol):
    """A controller that identifies on-line (:class:`companion.adaptive.AdaptiveController`)."""

    identifier: Identifier

    def observe(
        self,
        state: VehicleState,
        torque_flu_n_m: Any,
        thrust_n: float,
        omega_rad_s: list[float],
        rotation_known: bool = True,
    ) -> bool:
        """Feed the identifier one period the vehicle reports it applied (the attitude path,
        built with ``applied_input=True``; ``rotation_known`` False: its thrust only, the
        torques not known); True when an RLS iteration ran."""
        ...

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Impose a belief; identification carries on."""
        ...


class ControlLaw(Controller, Protocol):
    """What the adaptive wrapper needs of the law it wraps (both laws of
    :mod:`companion.controllers` offer it)."""

    costly_redesign: bool
    """True when :meth:`set_parameters` is expensive, so that the wrapper paces small moves."""
    omega_rad_s: list[float]
    """The rotor speeds the law commanded last, rad/s (the identifier's rotor momentum)."""

    @property
    def drag_coefficients(self) -> tuple[float, float, float]:
        """The F_res coefficients (N s^2/m^2, body FLU) of :meth:`update_kinematics`'s ``kin``."""
        ...

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Fly on another mass and inertia from now on."""
        ...

    def update_kinematics(
        self, state: VehicleState, ref: TrajectoryPoint, kin: tuple[float, ...]
    ) -> ControlOutput:
        """:meth:`update` with ``kin`` = :func:`companion.model.state_kinematics` of ``state``
        on :attr:`drag_coefficients`, computed once by the caller."""
        ...


class FixedBelief:
    """The part of :class:`ControlLaw` that a law without identification shares: it flies
    on the mass and inertia of its last :meth:`set_parameters` (``_mass``, ``_inertia``),
    and its wrench goes through the saturating inverse of eq (2) (``allocation``, with
    k2 ``_k2``) into its output (:meth:`allocated_output`)."""

    identifier: None = None
    _mass: float
    _inertia: np.ndarray
    _k2: float
    allocation: Allocation
    omega_rad_s: list[float]

    def allocated_output(
        self,
        t_s: float,
        wrench: tuple[float, float, float, float],
        attitude_q: tuple[float, float, float, float],
        body_rates_flu_rad_s: tuple[float, ...],
    ) -> ControlOutput:
        """The output for the wrench (U1, U2, U3, U0) asked for: the rotor speeds of the
        saturating inverse of eq (2) (kept in ``omega_rad_s``), the wrench and the motor
        thrusts they give, and the attitude path's targets ``attitude_q`` (w, x, y, z, FLU
        in NWU) and ``body_rates_flu_rad_s``."""
        alloc = self.allocation.solve(*wrench)
        w0, w1, w2, w3 = alloc.omega_sq_rad2_s2
        sqrt = math.sqrt
        self.omega_rad_s = [sqrt(w0), sqrt(w1), sqrt(w2), sqrt(w3)]
        k2 = self._k2
        wr0, wr1, wr2, wr3 = alloc.wrench
        return ControlOutput.from_floats(
            t_s,
            (
                wr0, wr1, wr2,
                k2 * w0, k2 * w1, k2 * w2, k2 * w3,
                *attitude_q,
                *body_rates_flu_rad_s,
            ),
            wr3,
            alloc.saturated,
            alloc.saturated_axes,
        )  # fmt: skip

    def estimate(self) -> ParameterEstimate:
        """The mass and inertia the law flies on."""
        return ParameterEstimate(mass_kg=self._mass, inertia_kg_m2=self._inertia.copy())

    def identified(self) -> ParameterEstimate:
        """No identifier: the belief flown."""
        return self.estimate()


def max_collective_thrust_n(vehicle: Vehicle) -> float:
    """Sum of every motor's thrust at full command: what normalised thrust 1.0 means."""
    return float(sum(m.curve.thrust_n[-1] for m in vehicle.motors))


def normalized_thrust(vehicle: Vehicle, thrust_n: float) -> float:
    """Collective thrust in N as the 0..1 fraction of the maximum (the attitude path)."""
    return float(np.clip(thrust_n / max_collective_thrust_n(vehicle), 0.0, 1.0))


def normalized_motor_commands(vehicle: Vehicle, motor_thrust_n: np.ndarray) -> np.ndarray:
    """Per-motor thrust (N) to normalised 0..1 commands through each motor's thrust curve."""
    pwm_us = np.array(
        [m.curve.pwm_for_thrust_us(f) for m, f in zip(vehicle.motors, motor_thrust_n, strict=True)]
    )
    return np.clip(vehicle.normalized_from_pwm(pwm_us), 0.0, 1.0)


class MotorCommandMap:
    """Per-motor thrust (N) to normalised 0..1 commands through each motor's thrust curve.

    The mapping of :func:`companion.control.normalized_motor_commands` (linear interpolation
    in each curve, clipped to the table's ends, then to 0..1) on plain-float tables built
    once: ``np.interp`` per motor per tick costs several microseconds, this a fraction.
    """

    def __init__(self, vehicle: Vehicle) -> None:
        span = float(vehicle.pwm_max_us - vehicle.pwm_min_us)
        pwm_min = float(vehicle.pwm_min_us)
        self._tables: list[tuple[list[float], list[float], list[float]]] = []
        for motor in vehicle.motors:
            xs = [float(f) for f in motor.curve.thrust_n]
            ys = [(float(p) - pwm_min) / span for p in motor.curve.pwm_us]
            slopes = [(ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
            self._tables.append((xs, ys, slopes))

    def commands(self, motor_thrust_n: Any) -> list[float]:
        """Normalised commands for the motors' thrusts (N), PX4 order."""
        thrusts = (
            motor_thrust_n.tolist() if isinstance(motor_thrust_n, np.ndarray) else motor_thrust_n
        )
        out = []
        for f, (xs, ys, slopes) in zip(thrusts, self._tables, strict=True):
            if f <= xs[0]:
                c = ys[0]
            elif f >= xs[-1]:
                c = ys[-1]
            else:
                k = bisect_right(xs, f) - 1
                c = ys[k] + slopes[k] * (f - xs[k])
            out.append(0.0 if c < 0.0 else (1.0 if c > 1.0 else c))
        return out

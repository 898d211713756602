"""The simulated vehicle's rotors: ESC command to steady rotor speed, torques, hover allocation.

Pure core: numbers in, numbers out.

The normalised command 0..1 (clipped to that range, as an ESC does) maps linearly to PWM,
each motor's own thrust curve gives the steady thrust F, the target speed is sqrt(F / k2),
clipped to [omega_min, omega_max] while armed (target 0 when disarmed). The plant lets the
speed follow the target through an exact first-order lag with the vehicle's time constant.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

import numpy as np

from companion.vehicle import MOTOR_COUNT, MotorCurve, Vehicle
from sitl.errors import PlantError

Omega2Table = tuple[list[float], list[float], list[float], float, float, float]
"""(command breakpoints, omega^2 = thrust / k2 there, slopes, x0, 1/step or 0, x_end)."""


def omega2_table(
    curve: MotorCurve, pwm_min_us: float, pwm_span_us: float, k2_n_s2: float
) -> Omega2Table:
    """A thrust curve as omega^2 = thrust / k2 against the normalised command 0..1.

    Commands beyond the table's ends get its end values, as MotorCurve.thrust_at_pwm_n does.
    """
    xs = [(float(x) - pwm_min_us) / pwm_span_us for x in curve.pwm_us]
    ys = [float(y) / k2_n_s2 for y in curve.thrust_n]
    slopes = [(ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
    slopes.append(0.0)
    steps = np.diff(xs)
    uniform = bool(np.allclose(steps, steps[0], rtol=1e-12, atol=0.0))
    return xs, ys, slopes, xs[0], (1.0 / float(steps[0]) if uniform else 0.0), xs[-1]


def motor_coefficients(
    vehicle: Vehicle, dt_s: float, *, motor_reaction_torque: bool
) -> tuple[float, ...]:
    """Per motor, acting on the step's mean omega^2 (w) and speeds a -> b over a step dt_s:
    k2, then roll k2 y_i w, pitch -k2 x_i w, yaw -s_i k1 w, h_z s_i Im (a+b)/2 and the
    reaction torque -s_i Im (b - a)/dt (zero without ``motor_reaction_torque``), 4 each."""
    k1 = float(vehicle.k1_n_m_s2)
    k2 = float(vehicle.k2_n_s2)
    im = float(vehicle.motor_inertia_kg_m2)
    pos_x = tuple(float(m.position_flu_m[0]) for m in vehicle.motors)
    pos_y = tuple(float(m.position_flu_m[1]) for m in vehicle.motors)
    spin = tuple(float(m.spin_sign) for m in vehicle.motors)
    reaction = im / dt_s if motor_reaction_torque else 0.0
    return (
        k2,
        *(k2 * y for y in pos_y),
        *(-k2 * x for x in pos_x),
        *(-s * k1 for s in spin),
        *(0.5 * s * im for s in spin),
        *(-s * reaction for s in spin),
    )


def command_tuple(motor_command: object) -> tuple[float, ...]:
    """A motor command (list, tuple, ndarray or any iterable of numbers) as plain floats."""
    kind = type(motor_command)
    if kind is list or kind is tuple:
        # the flight controller's plain list: skip the ndarray attempt's exception
        try:
            return tuple(map(float, motor_command))  # type: ignore[call-overload]
        except (TypeError, ValueError) as exc:
            raise PlantError(f"motor_command must be 4 numbers, got {motor_command!r}") from exc
    try:
        return tuple(motor_command.tolist())  # type: ignore[attr-defined]
    except AttributeError:
        try:
            return tuple(float(c) for c in motor_command)  # type: ignore[attr-defined]
        except (TypeError, ValueError) as exc:
            raise PlantError(f"motor_command must be 4 numbers, got {motor_command!r}") from exc


def target_speeds_rad_s(
    cmd: tuple[float, ...],
    tables: Sequence[Omega2Table],
    omega_min_rad_s: float,
    omega_max_rad_s: float,
) -> list[float]:
    """Armed steady-state rotor speeds for a command: thrust curve, then sqrt(F / k2), limits."""
    out = []
    lo, hi = omega_min_rad_s, omega_max_rad_s
    sqrt = math.sqrt
    for c, (xs, ys, slopes, x0, inv_step, x_end) in zip(cmd, tables, strict=True):
        # an ESC clips its input to the valid range; the table is thrust / k2 against the
        # normalised command, interpolated linearly in thrust like MotorCurve
        if x0 < c < x_end:
            # evenly spaced breakpoints (the usual bench table) index directly
            k = int((c - x0) * inv_step) if inv_step else bisect_right(xs, c) - 1
            w = sqrt(ys[k] + slopes[k] * (c - xs[k]))
        elif -math.inf < c <= x0:
            w = sqrt(ys[0])
        elif x_end <= c < math.inf:
            w = sqrt(ys[-1])
        else:
            raise PlantError(f"motor_command must be finite, got {cmd}")
        if w < lo:
            w = lo
        elif w > hi:
            w = hi
        out.append(w)
    return out


def hover_thrusts_n(vehicle: Vehicle) -> np.ndarray:
    """The four rotor thrusts (N) that give zero torque and a thrust equal to the weight.

    Solves eq (2)'s allocation for the vehicle (in thrust F_i = k2 omega_i^2):
    sum y_i F_i = 0, -sum x_i F_i = 0, -sum s_i (k1/k2) F_i = 0, sum F_i = M g.
    """
    ratio = float(vehicle.k1_n_m_s2) / float(vehicle.k2_n_s2)
    alloc = np.array(
        [
            [float(m.position_flu_m[1]) for m in vehicle.motors],
            [-float(m.position_flu_m[0]) for m in vehicle.motors],
            [-float(m.spin_sign) * ratio for m in vehicle.motors],
            [1.0] * MOTOR_COUNT,
        ]
    )
    weight = float(vehicle.mass_kg) * float(vehicle.gravity_m_s2)
    thrust = np.linalg.solve(alloc, np.array([0.0, 0.0, 0.0, weight]))
    if np.any(thrust <= 0.0):
        raise PlantError(f"the vehicle cannot hover: allocation needs thrusts {thrust}")
    return thrust


def commands_for_thrusts(vehicle: Vehicle, thrust_n: Sequence[float]) -> np.ndarray:
    """Normalised commands 0..1 whose steady-state thrusts are ``thrust_n`` (through each curve)."""
    pwm = np.array(
        [float(m.curve.pwm_for_thrust_us(f)) for m, f in zip(vehicle.motors, thrust_n, strict=True)]
    )
    return np.asarray(vehicle.normalized_from_pwm(pwm), dtype=float)

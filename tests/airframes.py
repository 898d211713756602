"""A realistic test airframe for identification tests (until the vehicle family ships).

Heavier than the paper's quadcopter, with what a real one has and the paper's does not: a
yaw torque-to-thrust ratio k1/k2 of 0.015 m (real propellers: 0.01-0.03 m; the paper's
5 m), a rotor inertia of 2e-5 kg m^2, slower motors (40 ms), a CoM 2.7 cm off the arms'
centre, products of inertia, and a +-4 % thrust spread between the motors.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from companion.vehicle import Motor, MotorCurve, Vehicle, save_vehicle

K2_N_S2 = 1.5e-5
YAW_RATIO_M = 0.015
"""k1 / k2: the yaw torque per newton of thrust."""
OMEGA_MIN_RAD_S, OMEGA_MAX_RAD_S = 150.0, 850.0
COM_FROM_CENTRE_FLU_M = np.array([0.02, -0.015, -0.01])
ARMS_FLU_M = ((0.2, -0.22), (-0.2, 0.22), (0.2, 0.22), (-0.2, -0.22))
SPINS = ("ccw", "ccw", "cw", "cw")
THRUST_SPREAD = (1.04, 0.96, 1.02, 0.985)
INERTIA_KG_M2 = np.array(
    [[0.021, -0.0015, 0.0006], [-0.0015, 0.025, -0.0004], [0.0006, -0.0004, 0.041]]
)
PWM_US = np.linspace(1000.0, 2000.0, 21)


def realistic_airframe(spread: tuple[float, ...] = THRUST_SPREAD) -> Vehicle:
    """The airframe; each motor's curve is ``spread`` times one that flattens near full."""
    c = (PWM_US - PWM_US[0]) / (PWM_US[-1] - PWM_US[0])
    f_min, f_max = K2_N_S2 * OMEGA_MIN_RAD_S**2, K2_N_S2 * OMEGA_MAX_RAD_S**2
    base = f_min + (f_max - f_min) * (1.6 * c - 0.6 * c * c)
    motors = tuple(
        Motor(
            index=i + 1,
            position_flu_m=np.array([x, y, 0.0]) - COM_FROM_CENTRE_FLU_M,
            spin=SPINS[i],
            curve=MotorCurve(PWM_US.copy(), np.round(base * spread[i], 6)),
        )
        for i, (x, y) in enumerate(ARMS_FLU_M)
    )
    return Vehicle(
        name="realistic-test-airframe",
        mass_kg=1.4,
        inertia_kg_m2=INERTIA_KG_M2.copy(),
        gravity_m_s2=9.8,
        drag_coefficient_n_s2_m2=np.array([0.04, 0.04, 0.08]),
        k1_n_m_s2=YAW_RATIO_M * K2_N_S2,
        k2_n_s2=K2_N_S2,
        motor_inertia_kg_m2=2e-5,
        omega_min_rad_s=OMEGA_MIN_RAD_S,
        omega_max_rad_s=OMEGA_MAX_RAD_S,
        time_constant_s=0.04,
        pwm_min_us=float(PWM_US[0]),
        pwm_max_us=float(PWM_US[-1]),
        motors=motors,
    )


def with_curve_scales(vehicle: Vehicle, scales: tuple[float, ...]) -> Vehicle:
    """The vehicle with each motor's thrust curve scaled (a bench's curve errors)."""
    return vehicle.with_motor_curves(
        {
            m.index: MotorCurve(m.curve.pwm_us, m.curve.thrust_n * s)
            for m, s in zip(vehicle.motors, scales, strict=True)
        }
    )


def with_com_error(vehicle: Vehicle, com_offset_flu_m: tuple[float, float, float]) -> Vehicle:
    """The belief of a vehicle whose true CoM is ``com_offset_flu_m`` from the believed one:
    the motor positions, measured from the believed CoM, are the true ones plus the offset."""
    off = np.asarray(com_offset_flu_m, dtype=float)
    motors = tuple(replace(m, position_flu_m=m.position_flu_m + off) for m in vehicle.motors)
    return replace(vehicle, motors=motors)


def write_pair(directory: Path, truth: Vehicle, nominal: Vehicle) -> tuple[str, str]:
    """Write truth and nominal vehicle files; their paths."""
    t, n = directory / "truth.toml", directory / "nominal.toml"
    save_vehicle(truth, t)
    save_vehicle(replace(nominal, name=nominal.name + "-nominal"), n)
    return str(t), str(n)

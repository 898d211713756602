"""Exact rigid-body data for identification tests: Euler's equations under a known wrench."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from companion.identification import IdentifierConfig
from companion.state import VehicleState
from companion.vehicle import Vehicle

WRENCH_GIVEN = IdentifierConfig(
    motor_reaction_torque=False, command_lag_s=0.0, rotation_start_s=0.0
)
"""The identifier told the applied wrench itself (no rotors, no lag model, no law flying on
the belief: the rotation rows start at once)."""


def multi_sine_torque_n_m(t_s: float) -> np.ndarray:
    """A torque exciting every axis (N m, body FLU)."""
    return 0.02 * np.array(
        [np.sin(2.1 * t_s), np.sin(1.3 * t_s + 1), np.sin(0.9 * t_s + 2) + 0.5 * np.sin(3.1 * t_s)]
    )


def rotorless(vehicle: Vehicle) -> Vehicle:
    """``vehicle`` without drag and rotor inertia: the body these data describe."""
    return vehicle.__class__(
        **{**vehicle.__dict__, "drag_coefficient_n_s2_m2": np.zeros(3), "motor_inertia_kg_m2": 0.0}
    )


def rigid_body_samples(
    truth: Vehicle,
    duration_s: float,
    torque_n_m: Callable[[float], np.ndarray] = multi_sine_torque_n_m,
    rate_hz: float = 250.0,
    physics_hz: float = 500.0,
    gyro_noise_rad_s: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Iterator[tuple[VehicleState, np.ndarray, float]]:
    """(measured state, torque applied over the period that ends then, thrust) per control
    period: ``truth``'s inertia by RK4, level, the thrust varying so the mass is excited;
    ``gyro_noise_rad_s`` white noise on the measured rates (needs ``rng``)."""
    inertia, mass, g = truth.inertia_kg_m2, truth.mass_kg, truth.gravity_m_s2
    inv = np.linalg.inv(inertia)

    def dw(w: np.ndarray, torque: np.ndarray) -> np.ndarray:
        return inv @ (torque - np.cross(w, inertia @ w))

    w = np.zeros(3)
    vel = np.zeros(3)
    dt = 1.0 / physics_hz
    sub = round(physics_hz / rate_hz)
    t = 0.0
    for k in range(round(duration_s * rate_hz)):
        tk = k / rate_hz
        torque = torque_n_m(tk)
        thrust = mass * g * (1 + 0.2 * np.sin(1.7 * tk))
        for _ in range(sub):
            k1 = dw(w, torque)
            k2 = dw(w + dt / 2 * k1, torque)
            k3 = dw(w + dt / 2 * k2, torque)
            k4 = dw(w + dt * k3, torque)
            w = w + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += dt
        vel = vel + sub * dt * np.array([0.0, 0.0, thrust / mass - g])  # level: thrust along z
        rate = w if rng is None else w + rng.normal(0.0, gyro_noise_rad_s, 3)
        yield VehicleState(t, np.zeros(3), vel, np.zeros(3), rate), torque, thrust

"""Plausibility of a valid vehicle for a propeller multirotor: warnings, not errors."""

from __future__ import annotations

import numpy as np

from companion.vehicle.description import MOTOR_COUNT, Vehicle

YAW_RATIO_RANGE_M = (0.005, 0.05)
"""Plausible k1/k2 (yaw torque per thrust) for a propeller: C_P D / (2 pi C_T), which is
0.01-0.03 m for real propellers from 5 to 18 inches (C_P/C_T 0.3-0.6, D 0.13-0.46 m)."""
ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N = 1e-4
"""Plausible rotor inertia per newton of hover thrust. A rotor's inertia is about half a
uniform rod's, 0.5 m_p D^2 / 12, plus the motor bell's; at hover (40-60 % throttle) real rotors
give 0.5e-5 (5-inch) .. 3.5e-5 (18-inch carbon, 35 g, ~12 N) kg m^2/N, and heavier rotors
would need more mass per newton than any propeller has. The bound is 3x the heaviest."""
THRUST_TO_WEIGHT_RANGE = (1.5, 8.0)
"""Below 1.5 a multirotor has no authority left to manoeuvre; above 8 only racers fly."""
HOVER_OMEGA_MARGIN = 0.1
"""Hover rotor speeds closer than this fraction of omega_min..omega_max to either limit
leave the controller too little room to steer."""


class VehiclePlausibilityWarning(UserWarning):
    """A vehicle file's numbers are implausible for a propeller multirotor; it still loads.

    :func:`load_vehicle` warns once per finding of :func:`plausibility_findings`; the console
    scripts print each as one line on stderr.
    """


def plausibility_findings(vehicle: Vehicle) -> tuple[str, ...]:
    """What is implausible about a valid vehicle for a propeller multirotor, one line each.

    Checks the yaw ratio k1/k2 (:data:`YAW_RATIO_RANGE_M`), the rotor inertia per newton of
    hover thrust (:data:`ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N`), the thrust-to-weight
    ratio of the motors' curves capped at k2 omega_max^2 (:data:`THRUST_TO_WEIGHT_RANGE`) and
    the hover speeds' distance to the limits (:data:`HOVER_OMEGA_MARGIN`). A vehicle that
    cannot hover at all is not judged on its hover speeds here.
    """
    findings = []
    ratio_m = vehicle.k1_n_m_s2 / vehicle.k2_n_s2
    lo, hi = YAW_RATIO_RANGE_M
    if not lo <= ratio_m <= hi:
        findings.append(
            f"yaw ratio k1/k2 = {ratio_m:.3g} m is outside {lo}..{hi} m "
            "(real propellers: 0.01-0.03 m)"
        )
    weight_n = vehicle.mass_kg * vehicle.gravity_m_s2
    per_n = vehicle.motor_inertia_kg_m2 / (weight_n / MOTOR_COUNT)
    if per_n > ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N:
        findings.append(
            f"rotor inertia {vehicle.motor_inertia_kg_m2:.3g} kg m^2 is {per_n:.3g} kg m^2 "
            f"per N of hover thrust, above {ROTOR_INERTIA_PER_HOVER_THRUST_MAX_KG_M2_N:g} "
            "(real rotors: 0.5e-5..3.5e-5)"
        )
    top_n = vehicle.k2_n_s2 * vehicle.omega_max_rad_s**2
    max_thrust_n = sum(min(float(m.curve.thrust_n[-1]), top_n) for m in vehicle.motors)
    lo, hi = THRUST_TO_WEIGHT_RANGE
    if not lo <= max_thrust_n / weight_n <= hi:
        findings.append(f"thrust-to-weight {max_thrust_n / weight_n:.2f} is outside {lo}..{hi}")
    thrust = vehicle.hover_thrusts_n()
    if np.all(thrust > 0):
        omega = np.sqrt(thrust / vehicle.k2_n_s2)
        span = vehicle.omega_max_rad_s - vehicle.omega_min_rad_s
        low = vehicle.omega_min_rad_s + HOVER_OMEGA_MARGIN * span
        high = vehicle.omega_max_rad_s - HOVER_OMEGA_MARGIN * span
        if omega.min() < low or omega.max() > high:
            findings.append(
                f"hover rotor speeds {omega.min():.0f}..{omega.max():.0f} rad/s are within "
                f"{HOVER_OMEGA_MARGIN:.0%} of the limits {vehicle.omega_min_rad_s:g}.."
                f"{vehicle.omega_max_rad_s:g} rad/s"
            )
    return tuple(findings)

"""The flight controller's parameters: PX4's names, defaults and the ranges PARAM_SET accepts."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.rate_params import PX4_DEFAULT_GAINS


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, allowed range (inclusive) and what it means."""

    default: float
    lo: float
    hi: float
    doc: str


PX4_RATE_GAIN_RANGES: dict[str, tuple[float, float]] = {
    "MC_ROLLRATE_P": (0.01, 0.5), "MC_ROLLRATE_I": (0.0, math.inf),
    "MC_ROLLRATE_D": (0.0, 0.01), "MC_PITCHRATE_P": (0.01, 0.6),
    "MC_PITCHRATE_I": (0.0, math.inf), "MC_PITCHRATE_D": (0.0, math.inf),
    "MC_YAWRATE_P": (0.0, 0.6), "MC_YAWRATE_I": (0.0, math.inf),
    "MC_YAWRATE_D": (0.0, math.inf),
}  # fmt: skip
"""PX4's rate-loop gains and their ranges (mc_rate_control_params.yaml; no max: inf), the
defaults those of :data:`companion.rate_params.PX4_DEFAULT_GAINS`. This rate loop works on
angular acceleration with the truth inertia, so they do not change it; they are there for a
companion that proposes and sets them (``companion fly --apply-rate-params``)."""

PARAM_SPECS: dict[str, ParamSpec] = {
    "COM_OF_LOSS_T": ParamSpec(1.0, 0.1, 60.0, "s without offboard setpoints before failsafe"),
    "COM_FAIL_ACT_T": ParamSpec(5.0, 0.0, 60.0, "s of Hold after a failsafe before landing"),
    "COM_MOT_EXP_T": ParamSpec(
        0.02, 0.004, 1.0, "s a per-motor command stays applied (then level hold; SITL only)"
    ),
    "COM_DISARM_LAND": ParamSpec(2.0, -1.0, 20.0, "s landed before auto-disarm (<= 0: off)"),
    "COM_DISARM_PRFLT": ParamSpec(10.0, -1.0, 60.0, "s armed without take-off before disarm"),
    "MPC_THR_HOVER": ParamSpec(0.5, 0.05, 0.95, "normalised hover thrust (derived default)"),
    "MPC_LAND_SPEED": ParamSpec(0.7, 0.1, 3.0, "m/s descent speed in AUTO.LAND"),
    "MIS_TAKEOFF_ALT": ParamSpec(2.5, 0.5, 50.0, "m take-off altitude above the ground"),
    "MC_ROLL_P": ParamSpec(6.5, 0.0, 20.0, "1/s roll attitude gain"),
    "MC_PITCH_P": ParamSpec(6.5, 0.0, 20.0, "1/s pitch attitude gain"),
    "MC_YAW_P": ParamSpec(2.8, 0.0, 10.0, "1/s yaw attitude gain"),
    "MC_ROLLRATE_MAX": ParamSpec(220.0, 0.0, 1800.0, "deg/s roll rate limit"),
    "MC_PITCHRATE_MAX": ParamSpec(220.0, 0.0, 1800.0, "deg/s pitch rate limit"),
    "MC_YAWRATE_MAX": ParamSpec(200.0, 0.0, 1800.0, "deg/s yaw rate limit"),
    # PX4's rate-loop gains, answered and kept as PX4 does (see PX4_RATE_GAIN_RANGES)
    **{
        name: ParamSpec(PX4_DEFAULT_GAINS[name], lo, hi, "PX4 rate-loop gain")
        for name, (lo, hi) in PX4_RATE_GAIN_RANGES.items()
    },
}


FAILSAFE_PARAMS = frozenset({"COM_OF_LOSS_T", "COM_FAIL_ACT_T", "COM_MOT_EXP_T"})
"""Timeouts of the setpoint-loss failsafes: larger is looser, refused while armed."""


def param_refusal(params: dict[str, float], name: str, value: float, armed: bool) -> str | None:
    """Why PARAM_SET ``name`` to ``value`` is refused, or None: an unknown name, a value
    outside its range, or a failsafe timeout raised while ``armed`` (``params`` the values
    now)."""
    spec = PARAM_SPECS.get(name)
    if spec is None:
        return f"unknown parameter {name}"
    value = float(value)
    if not (math.isfinite(value) and spec.lo <= value <= spec.hi):
        return f"{name} must be in [{spec.lo:g}, {spec.hi:g}], got {value:g}"
    if armed and name in FAILSAFE_PARAMS and value > params[name]:
        return (
            f"{name} cannot be raised while armed ({params[name]:g} -> {value:g}): "
            "it would weaken a failsafe"
        )
    return None

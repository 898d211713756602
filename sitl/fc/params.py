"""The flight controller's parameters: PX4's names, defaults and the ranges PARAM_SET accepts."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, allowed range (inclusive) and what it means."""

    default: float
    lo: float
    hi: float
    doc: str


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
}


FAILSAFE_PARAMS = frozenset({"COM_OF_LOSS_T", "COM_FAIL_ACT_T", "COM_MOT_EXP_T"})
"""Timeouts of the setpoint-loss failsafes: larger is looser, refused while armed."""

"""What an identified inertia means for the flight controller's own rate loop.

PX4's and ArduPilot's rate controllers are PIDs whose output is a normalised torque
(-1..1 of the airframe's torque authority), so the angular acceleration a gain gives is
gain * authority / I on each axis. Keeping the loop's behaviour (its bandwidth and damping)
when the inertia is found to differ from what the gains were tuned for therefore means
scaling every gain of an axis (P, I and D alike) by I_identified / I_tuned, times
authority_tuned / authority_now (the motors and geometry are those of the vehicle file both
times, so that factor is 1 here): the proportional-to-inertia rule an autotune's result
follows when only the inertia changed. The gains the vehicle flies are taken as tuned for
the companion's belief (the nominal vehicle file the flight started from); the body-axis
moments Ixx, Iyy, Izz scale roll, pitch and yaw.

The result is a parameter file for the user to review and load (QGroundControl ``.params``
for PX4, Mission Planner ``.parm`` for ArduPilot); nothing here talks to a vehicle. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from companion.errors import CompanionError

STACK_PX4 = "px4"
STACK_ARDUPILOT = "ardupilot"
AXES = ("roll", "pitch", "yaw")

PX4_DEFAULT_GAINS: dict[str, float] = {
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0,
}  # fmt: skip
"""PX4 v1.14 multicopter rate-controller defaults (mc_rate_control_params.c)."""
ARDUPILOT_DEFAULT_GAINS: dict[str, float] = {
    "ATC_RAT_RLL_P": 0.135, "ATC_RAT_RLL_I": 0.135, "ATC_RAT_RLL_D": 0.0036,
    "ATC_RAT_PIT_P": 0.135, "ATC_RAT_PIT_I": 0.135, "ATC_RAT_PIT_D": 0.0036,
    "ATC_RAT_YAW_P": 0.18, "ATC_RAT_YAW_I": 0.018, "ATC_RAT_YAW_D": 0.0,
}  # fmt: skip
"""ArduCopter rate-controller defaults (AC_AttitudeControl_Multi.cpp)."""
_AXIS_OF = {"ROLLRATE": 0, "PITCHRATE": 1, "YAWRATE": 2, "RLL": 0, "PIT": 1, "YAW": 2}
RATIO_LIMITS = (0.25, 4.0)
"""A proposal that would scale a gain by more than this is refused: the estimate, not the
airframe, is then the likely culprit."""
MAV_PARAM_TYPE_REAL32 = 9


class RateParamsError(CompanionError, ValueError):
    """Bad inertia, an unknown stack, or a scale outside :data:`RATIO_LIMITS`."""


def default_gains(stack: str) -> dict[str, float]:
    """The stack's default rate-loop gains by parameter name."""
    if stack == STACK_PX4:
        return dict(PX4_DEFAULT_GAINS)
    if stack == STACK_ARDUPILOT:
        return dict(ARDUPILOT_DEFAULT_GAINS)
    raise RateParamsError(f"stack must be {STACK_PX4} or {STACK_ARDUPILOT}, got {stack!r}")


def axis_of(name: str) -> int:
    """0, 1, 2 for a roll, pitch or yaw rate gain's parameter name."""
    for key, axis in _AXIS_OF.items():
        if f"_{key}_" in name:
            return axis
    raise RateParamsError(f"{name} is not a rate-loop gain")


def scaled_rate_gains(
    stack: str,
    identified_moments_kg_m2: Sequence[float],
    tuned_moments_kg_m2: Sequence[float],
    current: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Each rate gain times I_identified / I_tuned of its axis (module docstring).

    ``current`` overrides the stack's defaults for the gains the vehicle flies now.
    """
    ident = [float(v) for v in identified_moments_kg_m2]
    tuned = [float(v) for v in tuned_moments_kg_m2]
    if len(ident) != 3 or len(tuned) != 3:
        raise RateParamsError("need the three body-axis moments Ixx, Iyy, Izz")
    if not all(math.isfinite(v) and v > 0.0 for v in ident + tuned):
        raise RateParamsError(f"moments must be finite and > 0, got {ident} and {tuned}")
    ratios = [a / b for a, b in zip(ident, tuned, strict=True)]
    lo, hi = RATIO_LIMITS
    for axis, r in zip(AXES, ratios, strict=True):
        if not lo <= r <= hi:
            raise RateParamsError(f"{axis} inertia ratio {r:.3g} outside [{lo:g}, {hi:g}]")
    gains = default_gains(stack)
    if current:
        gains.update({k: float(v) for k, v in current.items() if k in gains})
    return {name: value * ratios[axis_of(name)] for name, value in gains.items()}


def format_qgc_params(gains: Mapping[str, float], system_id: int = 1, component_id: int = 1) -> str:
    """QGroundControl's ``.params`` text (tab-separated: vehicle, component, name, value,
    MAV_PARAM_TYPE), with a header saying where the values come from."""
    lines = [
        "# Onboard parameters for Vehicle 1",
        "#",
        "# Stack: PX4 Pro",
        "# Rate-loop gains scaled to the identified inertia (companion fly); review first",
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    for name, value in gains.items():
        lines.append(f"{system_id}\t{component_id}\t{name}\t{value:.6g}\t{MAV_PARAM_TYPE_REAL32}")
    return "\n".join(lines) + "\n"


def format_mission_planner_parm(gains: Mapping[str, float]) -> str:
    """Mission Planner's ``.parm`` text: ``NAME,VALUE`` lines, ``#`` comments."""
    lines = ["# Rate-loop gains scaled to the identified inertia (companion fly); review first"]
    lines += [f"{name},{value:.6g}" for name, value in gains.items()]
    return "\n".join(lines) + "\n"


def parameter_file_text(stack: str, gains: Mapping[str, float]) -> str:
    """The parameter file for ``stack``: PX4 QGroundControl .params, ArduPilot .parm."""
    if stack == STACK_PX4:
        return format_qgc_params(gains)
    if stack == STACK_ARDUPILOT:
        return format_mission_planner_parm(gains)
    raise RateParamsError(f"stack must be {STACK_PX4} or {STACK_ARDUPILOT}, got {stack!r}")


def write_parameter_file(path: str, stack: str, gains: Mapping[str, float]) -> None:
    """Write :func:`parameter_file_text` to ``path``; :class:`RateParamsError` naming the
    file when it cannot be written."""
    try:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(parameter_file_text(stack, gains))
    except OSError as exc:
        raise RateParamsError(f"cannot write {path}: {exc.strerror or exc}") from exc


def parse_parameter_file(text: str) -> dict[str, float]:
    """Name -> value of a ``.params`` or ``.parm`` text (the inverse of the formatters)."""
    out: dict[str, float] = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split("\t") if "\t" in line else line.split(",")
        if len(fields) == 5:
            out[fields[2]] = float(fields[3])
        elif len(fields) == 2:
            out[fields[0]] = float(fields[1])
        else:
            raise RateParamsError(f"not a parameter line: {raw!r}")
    return out

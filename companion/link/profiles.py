"""How each flight stack hands control to the companion (pure data)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink import mavutil

from companion.esc_status import ESC_STATUS_ID
from companion.link.errors import UnknownAutopilotError
from companion.link.preflight import ATC_ANGLE_BOOST, GUID_OPTIONS

mavlink = mavutil.mavlink

PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_LAND = 6
COPTER_MODE_GUIDED = mavlink.COPTER_MODE_GUIDED
"""ArduCopter's GUIDED: the custom_mode number (4) in HEARTBEAT and MAV_CMD_DO_SET_MODE."""
COPTER_MODE_LAND = mavlink.COPTER_MODE_LAND
"""ArduCopter's LAND (9): descends where it is and disarms on touchdown."""


AUTOPILOT_AUTO = "auto"
AUTOPILOT_PX4 = "px4"
AUTOPILOT_ARDUPILOT = "ardupilot"
AUTOPILOT_CHOICES = (AUTOPILOT_AUTO, AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT)


def px4_offboard(base_mode: int, custom_mode: int) -> bool:
    """HEARTBEAT modes that say PX4 OFFBOARD: the custom-mode flag and main mode 6 (PX4 packs
    main_mode << 16 | sub_mode << 24 into custom_mode)."""
    return (
        bool(base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        and (custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD
    )


def copter_guided(base_mode: int, custom_mode: int) -> bool:
    """HEARTBEAT modes that say ArduCopter GUIDED: the custom-mode flag and custom_mode 4
    (ArduCopter's custom_mode is its mode number, nothing packed)."""
    return (
        bool(base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        and custom_mode == COPTER_MODE_GUIDED
    )


@dataclass(frozen=True)
class AutopilotProfile:
    """How one flight stack hands control to the companion and takes it back (pure data).

    ``control_mode_params`` are MAV_CMD_DO_SET_MODE's param1..3 for the mode in which the
    vehicle follows the companion's setpoints; ``in_charge`` tells that mode from the
    HEARTBEAT's base_mode and custom_mode; ``land_command`` and ``land_params`` ask the
    vehicle to land by itself (the failsafes that cannot control any more).
    """

    name: str
    control_mode: str
    control_mode_params: tuple[float, ...]
    in_charge: Callable[[int, int], bool]
    land_command: int
    land_params: tuple[float, ...]
    land_action: str
    motor_output: bool
    preflight_params: tuple[str, ...] = ()
    motor_report_messages: tuple[int, ...] = (
        mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
        ESC_STATUS_ID,
    )
    """The messages in which the stack reports its motors: PX4's ACTUATOR_OUTPUT_STATUS
    (the mixer's PWM) and ESC_STATUS (rotor speeds, with ESC telemetry); ArduPilot's
    SERVO_OUTPUT_RAW."""


PX4_PROFILE = AutopilotProfile(
    name=AUTOPILOT_PX4,
    control_mode="OFFBOARD",
    control_mode_params=(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD, 0),
    in_charge=px4_offboard,
    land_command=mavlink.MAV_CMD_NAV_LAND,
    land_params=(0, 0, 0, math.nan, math.nan, math.nan, 0),
    land_action="MAV_CMD_NAV_LAND",
    motor_output=True,
)
"""PX4: OFFBOARD (main mode 6); per-motor HIL_ACTUATOR_CONTROLS exists (the SITL takes it)."""

_UNUSED_PARAMS_3_TO_7 = (0.0,) * 5
"""Zeros, not NaN, for DO_SET_MODE's unused params on ArduPilot: it converts COMMAND_LONG to
COMMAND_INT, whose x and y are integers."""

ARDUPILOT_PROFILE = AutopilotProfile(
    name=AUTOPILOT_ARDUPILOT,
    control_mode="GUIDED",
    control_mode_params=(
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        COPTER_MODE_GUIDED,
        *_UNUSED_PARAMS_3_TO_7,
    ),
    in_charge=copter_guided,
    # ArduCopter answers MAV_CMD_NAV_LAND by switching to LAND too; asking for the mode
    # directly goes through the same DO_SET_MODE path that entered GUIDED.
    land_command=mavlink.MAV_CMD_DO_SET_MODE,
    land_params=(
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        COPTER_MODE_LAND,
        *_UNUSED_PARAMS_3_TO_7,
    ),
    land_action="LAND mode",
    motor_output=False,
    preflight_params=(GUID_OPTIONS, ATC_ANGLE_BOOST),
    motor_report_messages=(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
)
"""ArduCopter: GUIDED (custom mode 4) with SET_ATTITUDE_TARGET; no per-motor offboard input."""


def resolve_autopilot(heartbeat_autopilot: int, choice: str = AUTOPILOT_AUTO) -> AutopilotProfile:
    """The profile to fly with: ``choice`` px4 or ardupilot as asked; auto from the
    HEARTBEAT's autopilot (MAV_AUTOPILOT_ARDUPILOTMEGA is ArduPilot, anything else keeps
    the PX4 behaviour this companion always had). :class:`UnknownAutopilotError` otherwise."""
    if choice == AUTOPILOT_PX4:
        return PX4_PROFILE
    if choice == AUTOPILOT_ARDUPILOT:
        return ARDUPILOT_PROFILE
    if choice != AUTOPILOT_AUTO:
        raise UnknownAutopilotError(
            f"autopilot must be one of {', '.join(AUTOPILOT_CHOICES)}, got {choice!r}"
        )
    if heartbeat_autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT_PROFILE
    return PX4_PROFILE


def autopilot_name(heartbeat_autopilot: int) -> str:
    """MAV_AUTOPILOT name of a heartbeat's autopilot (its number when unknown)."""
    entry = mavlink.enums["MAV_AUTOPILOT"].get(heartbeat_autopilot)
    return entry.name if entry is not None else str(heartbeat_autopilot)


def motor_output_refusal(profile: AutopilotProfile) -> str | None:
    """Why the per-motor output cannot fly this stack, or None when it can."""
    if profile.motor_output:
        return None
    return (
        f"{profile.name} takes no per-motor commands from a companion (HIL_ACTUATOR_CONTROLS "
        f"is PX4's simulator input); use --output attitude (SET_ATTITUDE_TARGET in "
        f"{profile.control_mode})"
    )

"""What the vehicle's heartbeats and status messages say."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink import mavutil

from companion.link.profiles import copter_guided, px4_offboard

mavlink = mavutil.mavlink

_NOT_VEHICLE_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
    }
)


ECHO_BACKLOG = 16
"""Setpoint echoes kept for the runtime to judge (a few control periods at the echo rate)."""


@dataclass
class VehicleInfo:
    """What the vehicle's heartbeats say."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    last_heartbeat_s: float = -math.inf
    heartbeats: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    sys_states: int = 0
    """How many EXTENDED_SYS_STATE messages said the landed state."""
    address: tuple[str, int] | None = None
    """The UDP address its heartbeat came from (None on a stream link): the only one heard."""
    attitude_target: tuple[tuple[float, ...], float] | None = None
    """The last ATTITUDE_TARGET: the attitude it flies (q of FRD in NED) and thrust 0..1."""
    attitude_targets: int = 0
    attitude_echoes: list[tuple[float, tuple[float, ...], float]] = field(default_factory=list)
    """ATTITUDE_TARGETs not yet judged, oldest first (at most :data:`ECHO_BACKLOG`): vehicle
    time s, q of FRD in NED, thrust 0..1."""
    motor_outputs_pwm_us: tuple[float, ...] | None = None
    """The last PWM motor report (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW): the motors'
    outputs in PX4 order, us."""
    motor_outputs_time_s: float = -math.inf
    """Its time_usec, on the vehicle's clock, s."""
    motor_output_reports: int = 0
    motor_echoes: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    """PWM motor reports not yet judged, oldest first (at most :data:`ECHO_BACKLOG`): vehicle
    time s, PWM us in PX4 order."""

    def add_echo(self, echoes: list, echo: tuple) -> None:
        """Append ``echo`` to one of the echo lists, dropping the oldest beyond the backlog."""
        echoes.append(echo)
        if len(echoes) > ECHO_BACKLOG:
            del echoes[0]

    @property
    def armed(self) -> bool:
        """SAFETY_ARMED is set in base_mode."""
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def offboard(self) -> bool:
        """The vehicle reports PX4 OFFBOARD."""
        return px4_offboard(self.base_mode, self.custom_mode)

    @property
    def guided(self) -> bool:
        """The vehicle reports ArduCopter GUIDED."""
        return copter_guided(self.base_mode, self.custom_mode)


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """True for a heartbeat of an autopilot, not of a ground station or companion."""
    return mav_type not in _NOT_VEHICLE_TYPES and autopilot != mavlink.MAV_AUTOPILOT_INVALID

"""What a flight is configured with, and how it can end (exit codes)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.errors import CompanionError
from companion.flood_probe import FLOOD_PROBE_EVERY_TICKS
from companion.link import (
    AUTOPILOT_AUTO,
    AUTOPILOT_CHOICES,
)
from companion.takeoff import SETTLE_S, TAKEOFF_MIN_S, TAKEOFF_SPEED_M_S
from companion.telemetry_gate import GateLimits

OUTPUT_MOTORS = "motors"
OUTPUT_ATTITUDE = "attitude"
MOTOR_OUTPUTS_AUTO = "auto"
MOTOR_OUTPUTS_PWM = "pwm"
MOTOR_OUTPUTS_RPM = "rpm"
MOTOR_OUTPUTS_OFF = "off"
MOTOR_OUTPUTS_CHOICES = (
    MOTOR_OUTPUTS_AUTO,
    MOTOR_OUTPUTS_PWM,
    MOTOR_OUTPUTS_RPM,
    MOTOR_OUTPUTS_OFF,
)
"""The attitude path's motor-output sources: auto (PWM from 45 Hz, else the rotor speeds),
pwm only (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW), rpm only (ESC_STATUS), off (mass only)."""


EXIT_OK = 0
EXIT_ABORTED = 3
EXIT_FAILSAFE = 4
EXIT_UNTRUSTED = 5
"""The vehicle stopped obeying (disarmed, landed or off the commanded path while flying) or
its telemetry failed the plausibility gate."""
EXIT_INTERRUPTED = 130


SLOW_TELEMETRY_HZ = 2.0
DEFAULT_GATE = GateLimits()


class RuntimeConfigError(CompanionError, ValueError):
    """The flight was configured with impossible settings."""


@dataclass(frozen=True)
class FlightConfig:
    """Settings of one flight (times on the vehicle's clock unless they say wall)."""

    output: str = OUTPUT_MOTORS
    rate_hz: float = 250.0
    adaptive: bool = True
    lockstep: bool = False
    prestream_s: float = 0.5
    takeoff_speed_m_s: float = TAKEOFF_SPEED_M_S
    takeoff_min_s: float = TAKEOFF_MIN_S
    settle_s: float = SETTLE_S
    descent_speed_m_s: float = 0.6
    land_below_ground_m: float = 0.15
    land_timeout_s: float = 10.0
    brake_s: float = 1.5
    hold_s: float = 2.0
    stale_timeout_wall_s: float = 1.0
    link_timeout_wall_s: float = 3.0
    kick_wall_s: float = 0.1
    command_timeout_wall_s: float = 1.0
    command_retries: int = 3
    slow_telemetry_hz: float = SLOW_TELEMETRY_HZ
    autopilot: str = AUTOPILOT_AUTO
    """auto (from HEARTBEAT.autopilot), px4 or ardupilot."""
    gate: GateLimits = DEFAULT_GATE
    """What telemetry the companion believes (see :mod:`companion.telemetry_gate`)."""
    max_tilt_rad: float = math.radians(75.0)
    """Airborne tilt beyond this: the vehicle is not following the commands."""
    max_tracking_error_m: float = 3.0
    """Airborne distance from the reference beyond this: the vehicle is not following."""
    motor_outputs: str = MOTOR_OUTPUTS_AUTO
    """Attitude path: auto (ask for the stack's motor outputs and identify the whole body
    from them when they come), pwm or rpm (only that source) or off (mass only); see
    :data:`MOTOR_OUTPUTS_CHOICES`."""
    motor_output_rate_hz: float = 250.0
    """The rate asked for the motor-output report (PX4 sends it at most once per mixer
    cycle, ArduPilot at most 0.8 SCHED_LOOP_RATE; see docs/sitl.md)."""
    flood_probe_every_ticks: int = FLOOD_PROBE_EVERY_TICKS
    """Motor path in real time, unsigned: one control tick in this many leaves its state
    unanswered (0: never), so that a per-motor flood that loses every race to our commands
    is flown and seen (:mod:`companion.flood_probe`)."""

    def __post_init__(self) -> None:
        if self.motor_outputs not in MOTOR_OUTPUTS_CHOICES:
            raise RuntimeConfigError(
                f"motor_outputs must be one of {', '.join(MOTOR_OUTPUTS_CHOICES)}, "
                f"got {self.motor_outputs!r}"
            )
        if self.output not in (OUTPUT_MOTORS, OUTPUT_ATTITUDE):
            raise RuntimeConfigError(f"output must be motors or attitude, got {self.output!r}")
        if self.autopilot not in AUTOPILOT_CHOICES:
            raise RuntimeConfigError(
                f"autopilot must be one of {', '.join(AUTOPILOT_CHOICES)}, got {self.autopilot!r}"
            )
        positive = (
            "rate_hz",
            "takeoff_speed_m_s",
            "takeoff_min_s",
            "descent_speed_m_s",
            "brake_s",
            "stale_timeout_wall_s",
            "link_timeout_wall_s",
            "kick_wall_s",
            "command_timeout_wall_s",
            "max_tilt_rad",
            "max_tracking_error_m",
            "motor_output_rate_hz",
        )
        probe = self.flood_probe_every_ticks
        if type(probe) is not int or probe < 0 or probe == 1:
            raise RuntimeConfigError(
                f"flood_probe_every_ticks must be 0 (never) or an integer of at least 2, "
                f"got {probe!r}"
            )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RuntimeConfigError(f"{name} must be finite and > 0, got {value!r}")

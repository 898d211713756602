"""Which loop drives the motors, and the loops themselves, for the PX4-like flight controller.

:class:`OutputSelection` is the output half of :class:`sitl.fc.controller.FlightController`:
from the mode the mode machine is in and the setpoints it kept, it picks what drives the
motors (the motor path's commands, the offboard attitude setpoint, the level hold of an
expired motor command, or the position loop for Hold, Land and Take-off), runs the attitude
and rate loops (:mod:`sitl.fc.attitude`) and the allocation (:mod:`sitl.fc.mixer`), and keeps
what the loops track (ATTITUDE_TARGET) and the collective thrust the land detector judges.
Pure core: the simulated time and the measurement are inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from companion import frames
from companion.control import max_collective_thrust_n
from companion.vehicle import MOTOR_COUNT, Vehicle
from sitl.fc.attitude import (
    AttitudeTarget,
    RateController,
    attitude_rate_setpoint,
    quat_from_thrust_yaw,
    yaw_of,
)
from sitl.fc.land_detector import LandDetector
from sitl.fc.mixer import Allocator
from sitl.fc.modes import LAND, OFFBOARD, TAKEOFF, FlightMode, LandedState, SetpointKind, Severity
from sitl.fc.position import PositionController
from sitl.sensors import FlatMeasurement

if TYPE_CHECKING:
    from sitl.sensors import Measurement


class OutputSelection:
    """The output half of the flight controller (see the module docstring).

    It owns the loops, the allocator and what they last produced. What it reads of the mode
    machine is declared below; :class:`~sitl.fc.controller.FlightController` sets it.
    """

    # set by the mode machine
    armed: bool
    mode: FlightMode
    params: dict[str, float]
    _land: LandDetector
    _sp_kind: SetpointKind
    _sp_times: tuple[float, float]
    _sp_q: tuple[float, float, float, float] | None
    _sp_rates: tuple[float, float, float]
    _sp_rate_given: tuple[bool, bool, bool]
    _sp_thrust: float | None
    _sp_type_mask: int
    _sp_motors: list[float]
    _sp_motors_armed: bool
    _pos_target: list[float]
    _yaw_target: float
    _say: Callable[[float, Severity, str], None]

    def __init__(self, vehicle: Vehicle) -> None:
        self.allocator = Allocator(vehicle)
        self.max_thrust_n = max_collective_thrust_n(vehicle)
        self._rate_loop = RateController(vehicle.inertia_kg_m2)
        self._position_loop = PositionController(vehicle.gravity_m_s2)
        # yaw the motor path's expiry hold keeps; None while motor commands are fresh
        self._motor_hold_yaw: float | None = None
        self.motor_command: list[float] = [0.0] * MOTOR_COUNT
        self._collective = 0.0
        # motor path: the command whose collective is not computed yet (done when read)
        self._collective_cmd: list[float] | None = None
        # None: the demand is the collective (the motor path)
        self._thrust_demand: float | None = 0.0
        self._last_motor_cmd: list[float] | None = None
        self._target_q: tuple[float, float, float, float] | None = None
        self._target_rates = (0.0, 0.0, 0.0)
        self._target_type_mask = 0
        self._published: tuple[float, tuple[float, float, float, float], float, int] | None = None
        """An offboard attitude setpoint taken since the attitude loop last ran: its time, its
        attitude (NWU/FLU), thrust and type mask. PX4's receiver publishes each one in OFFBOARD
        as ``vehicle_attitude_setpoint``, and its ATTITUDE_TARGET stream sends the newest, so
        the echo shows it even when a per-motor command replaced it before a cycle flew it."""

    @property
    def collective_thrust(self) -> float:
        """The collective thrust now, fraction 0..1 of the maximum (ATTITUDE_TARGET.thrust)."""
        cmd = self._collective_cmd
        if cmd is not None:
            # computed when read: the motor path changes its command every cycle, and only
            # the land detector and ATTITUDE_TARGET look at this
            self._collective = sum(self.allocator.thrusts_for_commands(cmd)) / self.max_thrust_n
            self._collective_cmd = None
        return self._collective

    @collective_thrust.setter
    def collective_thrust(self, value: float) -> None:
        self._collective = value
        self._collective_cmd = None

    @property
    def attitude_target(self) -> AttitudeTarget | None:
        """The newest attitude target, in MAVLink frames: an offboard attitude setpoint taken
        since the attitude loop last ran (stamped when taken), else what the loop tracks
        now; None when the loop is idle and no such setpoint came."""
        published = self._published
        if published is None and self._target_q is None:
            return None
        rates = frames.flu_to_frd(np.array(self._target_rates)).tolist()
        rate_frd = (rates[0], rates[1], rates[2])
        if published is not None:
            stamp_s, q_sp, thrust, type_mask = published
            q = frames.quat_nwu_flu_to_ned_frd(np.array(q_sp)).tolist()
            return AttitudeTarget((q[0], q[1], q[2], q[3]), rate_frd, thrust, type_mask, stamp_s)
        q = frames.quat_nwu_flu_to_ned_frd(np.array(self._target_q)).tolist()
        return AttitudeTarget(
            q_ned_frd=(q[0], q[1], q[2], q[3]),
            rate_frd_rad_s=rate_frd,
            thrust=self.collective_thrust,
            type_mask=self._target_type_mask,
        )

    def _thrust_for_land_detector(self) -> float:
        """The collective thrust the land detector judges: the demand, or on the motor path
        (no demand) the collective of the motor command."""
        return self.collective_thrust if self._thrust_demand is None else self._thrust_demand

    def _reset_integrators(self) -> None:
        self._rate_loop.reset()
        self._position_loop.reset()

    def _idle(self) -> list[float]:
        self._target_q = None
        self._published = None
        self.collective_thrust = 0.0
        self._thrust_demand = 0.0
        self._last_motor_cmd = None
        return [0.0] * MOTOR_COUNT

    def _output(
        self, t_s: float, dt: float, pos: list[float], vel: list[float], meas: Measurement
    ) -> list[float]:
        if not self.armed:
            return self._idle()
        landed = self._land.state == LandedState.ON_GROUND
        if self.mode == OFFBOARD:
            if self._sp_kind == SetpointKind.MOTORS:
                if t_s - self._sp_times[0] > self.params["COM_MOT_EXP_T"]:
                    return self._motors_expired(t_s, dt, meas, landed)
                self._motor_hold_yaw = None
                self._target_q = None
                cmd = list(self._sp_motors) if self._sp_motors_armed else [0.0] * MOTOR_COUNT
                if cmd != self._last_motor_cmd:
                    self._last_motor_cmd = cmd
                    self._collective_cmd = cmd
                self._thrust_demand = None
                return cmd
            if self._sp_kind == SetpointKind.ATTITUDE:
                return self._offboard_attitude(dt, meas, landed)
            return self._idle()
        if landed and self.mode != TAKEOFF:
            self._reset_integrators()
            return self._idle()
        q_sp, thrust = self._position_control(dt, pos, vel, meas)
        self._target_type_mask = 0
        return self._attitude_control(
            dt, meas, q_sp, (0.0, 0.0, 0.0), (False, False, False), thrust, landed
        )

    def _motors_expired(
        self, t_s: float, dt: float, meas: Measurement, landed: bool
    ) -> list[float]:
        """The motor path's command is older than COM_MOT_EXP_T: level at hover thrust (idle
        on the ground) until new commands come or the setpoint-loss failsafe takes over."""
        if self._motor_hold_yaw is None:
            self._motor_hold_yaw = yaw_of(meas.quat_nwu_flu.tolist())
            # the rate loop has not run on the motor path: its integrators are stale
            self._reset_integrators()
            self._say(t_s, Severity.WARNING, "Motor commands stopped: holding level")
        if landed:
            return self._idle()
        hover = self.params["MPC_THR_HOVER"]
        self._target_type_mask = 0
        self._thrust_demand = hover
        q_level = quat_from_thrust_yaw((0.0, 0.0, 1.0), self._motor_hold_yaw)
        return self._attitude_control(
            dt, meas, q_level, (0.0, 0.0, 0.0), (False, False, False), hover, landed
        )

    def _offboard_attitude(self, dt: float, meas: Measurement, landed: bool) -> list[float]:
        thrust = self._sp_thrust if self._sp_thrust is not None else self.params["MPC_THR_HOVER"]
        # attitude_setpoint admits only an attitude or roll and pitch rates: q_sp None means
        # a rate setpoint
        q_sp = self._sp_q
        self._target_type_mask = self._sp_type_mask
        self._thrust_demand = thrust
        return self._attitude_control(
            dt, meas, q_sp, self._sp_rates, self._sp_rate_given, thrust, landed
        )

    def _position_control(
        self, dt: float, pos: list[float], vel: list[float], meas: Measurement
    ) -> tuple[tuple[float, float, float, float], float]:
        """The position loop's thrust vector as an attitude (at the held yaw) and thrust."""
        descent = self.params["MPC_LAND_SPEED"] if self.mode == LAND else None
        hover = self.params["MPC_THR_HOVER"]
        tx, ty, tz, norm = self._position_loop.thrust_vector(
            dt, pos, vel, self._pos_target, descent, hover
        )
        # the land detector looks at the vertical demand: tilt and torque on the ground
        # (integrators pushing against it) must not look like flying
        self._thrust_demand = tz
        return quat_from_thrust_yaw((tx, ty, tz), self._yaw_target), norm

    def _attitude_control(
        self,
        dt: float,
        meas: Measurement,
        q_sp: tuple[float, float, float, float] | None,
        rate_ff: tuple[float, float, float],
        rate_given: tuple[bool, bool, bool],
        thrust: float,
        landed: bool,
    ) -> list[float]:
        """Attitude P (PX4) + rate PID on angular acceleration, then allocation."""
        if type(meas) is FlatMeasurement:
            flat = meas.flat
            q, rate = flat[12:16], flat[0:3]
        else:
            q = meas.quat_nwu_flu.tolist()
            rate = meas.gyro_flu_rad_s.tolist()
        p = self.params
        limits = (
            math.radians(p["MC_ROLLRATE_MAX"]),
            math.radians(p["MC_PITCHRATE_MAX"]),
            math.radians(p["MC_YAWRATE_MAX"]),
        )
        if q_sp is not None:
            att_rate = attitude_rate_setpoint(
                q, q_sp, (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
            )
            rate_sp = [att_rate[i] + rate_ff[i] for i in range(3)]
        else:
            rate_sp = [rate_ff[i] if rate_given[i] else 0.0 for i in range(3)]
        rate_sp = [min(max(rate_sp[i], -limits[i]), limits[i]) for i in range(3)]
        self._target_q = q_sp if q_sp is not None else (q[0], q[1], q[2], q[3])
        self._published = None
        self._target_rates = (rate_sp[0], rate_sp[1], rate_sp[2])

        torque = self._rate_loop.torque_flu_n_m(dt, rate, rate_sp, landed)
        thrust_n = thrust * self.max_thrust_n
        motor_thrust = self.allocator.motor_thrusts_n(torque, thrust_n)
        self.collective_thrust = sum(motor_thrust) / self.max_thrust_n
        self._last_motor_cmd = None
        return self.allocator.commands_for_thrusts(motor_thrust)

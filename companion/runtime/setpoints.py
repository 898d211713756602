"""Output encoding: what the runtime sends the vehicle each period, and the last of it.

A :class:`SetpointSender` turns a control output into the setpoint of the flown path
(HIL_ACTUATOR_CONTROLS on the motor path, SET_ATTITUDE_TARGET on the attitude path), tells
the :class:`~companion.follow_monitor.FollowMonitor` what went out, and keeps the last
setpoint so that the loop can hold it between ticks (a lock-step vehicle advances only on
setpoints). Idle and level-hold setpoints are sent the same way.

Each setpoint is stamped with the vehicle time of the state it answers. A setpoint sent again
because its answer is late keeps its stamp (:meth:`SetpointSender.resend`): a lock-step
vehicle takes it as the same setpoint, not as another step. One held for a newer state is
stamped with that state's time (:meth:`SetpointSender.hold`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from companion import frames
from companion.control import ControlOutput, MotorCommandMap, max_collective_thrust_n
from companion.follow_monitor import FollowMonitor
from companion.link import Link
from companion.runtime.config import OUTPUT_MOTORS, FlightConfig
from companion.state import VehicleState
from companion.vehicle import Vehicle

NO_MOTOR_COMMANDS = [math.nan] * 4
"""The table's motor commands on the attitude path (the vehicle allocates)."""


class SetpointSender:
    """Encodes and sends the setpoints of one flight (see the module docstring)."""

    def __init__(
        self,
        link: Link,
        nominal: Vehicle,
        config: FlightConfig,
        follow: FollowMonitor,
        clock: Callable[[], float],
    ) -> None:
        self.link = link
        self.config = config
        self.follow = follow
        self.clock = clock
        self.motors = config.output == OUTPUT_MOTORS
        self._motor_map = MotorCommandMap(nominal)
        self._max_thrust_n = max_collective_thrust_n(nominal)
        self.hover_thrust_norm = min(
            1.0, nominal.mass_kg * nominal.gravity_m_s2 / self._max_thrust_n
        )
        """The nominal hover thrust as a fraction of the maximum (the level hold's)."""
        self.last: Callable[[float], None] | None = None
        """Sends the last setpoint again, given its stamp (s); None before the first."""
        self.last_t_s = 0.0
        """The last setpoint's stamp: the vehicle time of the state it answered, s."""
        self.last_wall_s = -math.inf
        """When the last setpoint went out (wall clock)."""
        self.presend_wall_s = 0.0
        """When the last control output was encoded and about to be sent (wall clock)."""

    def idle(self, state: VehicleState | None) -> None:
        """Zero motor commands, or a level attitude at zero thrust (before take-off)."""
        self.follow.forget()
        t = 0.0 if state is None else state.t_s
        link = self.link
        if self.motors:
            armed = link.vehicle is not None and link.vehicle.armed
            lockstep = self.config.lockstep

            def send(t: float) -> None:
                link.send_actuator_controls(t, np.zeros(4), armed, lockstep)
        else:
            q = _level(state)

            def send(t: float) -> None:
                link.send_attitude_target(t, q, np.zeros(3), 0.0)

        self.emit(send, t)

    def level_hold(self, state: VehicleState | None) -> None:
        """Level attitude at the nominal hover thrust: what the motor path sends while no
        fresh state arrives (the vehicle's own attitude loop keeps it upright; a per-motor
        command from an old state could flip it)."""
        self.follow.forget()
        t = 0.0 if state is None else state.t_s
        q = _level(state)
        thrust = self.hover_thrust_norm
        link = self.link

        def send(t: float) -> None:
            link.send_attitude_target(t, q, np.zeros(3), thrust)

        self.emit(send, t)

    def output(self, out: ControlOutput) -> tuple[list[float], float]:
        """Send a control output; (the motor commands sent, the normalised thrust)."""
        link = self.link
        # normalized_thrust of companion.control, on plain floats.
        thrust_norm = out.thrust_n / self._max_thrust_n
        thrust_norm = 0.0 if thrust_norm < 0.0 else (1.0 if thrust_norm > 1.0 else thrust_norm)
        if self.motors:
            cmds = self._motor_map.commands(out.motor_thrust_n)
            self.follow.sent_motors(cmds, out.t_s)
            lockstep = self.config.lockstep

            def send(t_s: float) -> None:
                link.send_actuator_controls(t_s, cmds, True, lockstep)
        else:
            cmds = NO_MOTOR_COMMANDS
            self.follow.sent_attitude(
                np.asarray(out.attitude_target_nwu_flu, dtype=float).tolist(), thrust_norm, out.t_s
            )

            def send(t_s: float) -> None:
                link.send_attitude_target(
                    t_s, out.attitude_target_nwu_flu, out.rate_target_flu_rad_s, thrust_norm
                )

        self.presend_wall_s = self.clock()
        self.emit(send, out.t_s)
        return cmds, thrust_norm

    def emit(self, send: Callable[[float], None], t_s: float) -> None:
        """Send now, stamped ``t_s``, and remember ``send`` as the last setpoint."""
        send(t_s)
        self.last = send
        self.last_t_s = t_s
        self.last_wall_s = self.clock()

    def resend(self) -> None:
        """Send the last setpoint again, as it was (its answer is late)."""
        assert self.last is not None
        self.emit(self.last, self.last_t_s)

    def hold(self, state: VehicleState) -> None:
        """Send the last setpoint again as the answer to the newer ``state``."""
        assert self.last is not None
        self.emit(self.last, state.t_s)


def _level(state: VehicleState | None) -> np.ndarray:
    """A level attitude at the state's heading (north without a state)."""
    yaw = 0.0 if state is None else float(state.euler_rad[2])
    return frames.quat_from_euler(np.array([0.0, 0.0, yaw]))

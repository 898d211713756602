"""The in-process harness's attitude output path: the SITL's PX4-like attitude loop fed with
the companion's attitude targets (offboard and arming as over MAVLink), and the flight
controller's motor outputs reported back late and sparse, paired with the states through
:class:`companion.motor_outputs.MotorOutputAligner` for the identifier, as ``companion fly``
does. Used by :func:`sitl.harness.run_flight`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion import frames
from companion.control import AdaptiveControl, normalized_thrust
from companion.motor_outputs import KIND_PWM, RAD_S_PER_RPM, MotorOutputAligner, MotorOutputModel
from companion.state import VehicleState
from companion.vehicle import Vehicle
from sitl.fc import OFFBOARD, FlightController


class AttitudePath:
    """The SITL's PX4-like attitude loop fed with the companion's attitude targets, and its
    motor outputs reported back (when ``motor_outputs`` is not "none").

    ``motor_outputs``: "pwm", "rpm" or "none", reported every ``1 / motor_output_rate_hz``
    and ``motor_output_latency_s`` late (see :mod:`sitl.harness`).
    """

    def __init__(
        self,
        fc: FlightController,
        nominal: Vehicle,
        motor_outputs: str,
        motor_output_rate_hz: float,
        motor_output_latency_s: float,
    ) -> None:
        self.fc = fc
        self.nominal = nominal
        self._offboard = OFFBOARD
        self._in_offboard = False
        self.kind = motor_outputs
        self.aligner = (
            None
            if self.kind == "none"
            else MotorOutputAligner(MotorOutputModel(nominal), self.kind)
        )
        self._interval_s = 1.0 / motor_output_rate_hz
        self._latency_s = motor_output_latency_s
        self._next_report_s = -math.inf
        # reports sent, not yet arrived: (arrival time, stamp, values)
        self._in_flight: list[tuple[float, float, list[float]]] = []

    def report(self, t_s: float, cmd: list[float], omega_rad_s: list[float]) -> None:
        """The motor-output stream at FC time ``t_s``: the command the mixer wrote (as PWM)
        or the rotors' speeds (as rpm), sent when the stream's interval has passed."""
        if self.aligner is None or t_s + 1e-9 < self._next_report_s:
            return
        self._next_report_s = max(self._next_report_s + self._interval_s, t_s)
        if self.kind == KIND_PWM:
            values = self.fc.allocator.pwm_for_commands_us(cmd)
        else:
            values = [float(round(w / RAD_S_PER_RPM)) for w in omega_rad_s]  # int32 rpm
        self._in_flight.append((t_s + self._latency_s, t_s, values))

    def observe(self, ctrl: AdaptiveControl, t_s: float, state: VehicleState) -> None:
        """Buffer the state, take the reports that arrived by ``t_s`` and feed the periods
        they cover to the controller's identifier."""
        aligner = self.aligner
        if aligner is None:
            return
        aligner.add_state(t_s, state)
        flight = self._in_flight
        while flight and flight[0][0] <= t_s + 1e-9:
            _, stamp, values = flight.pop(0)
            aligner.add_report(stamp, values)
        for s in aligner.take_ready():
            ctrl.observe(s.state, s.torque_flu_n_m, s.thrust_n, s.omega_rad_s, s.torque_known)

    def command(self, t_s: float, out: Any, meas: Any, state: VehicleState) -> np.ndarray:
        if self.aligner is not None:
            # what the flight controller's loops act on, for the fit between sparse reports
            self.aligner.add_inputs(
                t_s, state.euler_rad, state.rate_flu_rad_s, out.attitude_target_nwu_flu,
                out.rate_target_flu_rad_s, out.thrust_n,
            )  # fmt: skip
        q = frames.quat_nwu_flu_to_ned_frd(out.attitude_target_nwu_flu)
        rates = frames.flu_to_frd(out.rate_target_flu_rad_s)
        thrust = normalized_thrust(self.nominal, out.thrust_n)
        self.fc.attitude_setpoint(t_s, q, rates, thrust, 0)
        if not self._in_offboard and self.fc.offboard_stream_ok(t_s):
            self._in_offboard = self.fc.command_set_mode(t_s, self._offboard).accepted
        if self._in_offboard and not self.fc.armed:
            self.fc.command_arm(t_s, True)
        return np.array(self.fc.update(t_s, meas))

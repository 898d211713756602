"""Failsafe policy: does the vehicle obey the companion?

Pure judgements on what the vehicle reports, each returning what it means for the flight
(a :class:`Judgement`) or None when all is well; the runtime acts on them (a failsafe
with a clear reason, the vehicle asked to land, a non-zero exit):

- airborne, tilted beyond ``max_tilt_rad`` or further than ``max_tracking_error_m`` from
  the reference (:func:`disobedience`);
- the vehicle's echo of the setpoints it flies (ATTITUDE_TARGET, the motor outputs)
  matches none of those sent, or its motor outputs are off while flying;
- EXTENDED_SYS_STATE says on the ground during the trajectory;
- the HEARTBEAT says disarmed while flying (on the ground in the landing: its own
  auto-disarm, landed), or out of the control mode (OFFBOARD, GUIDED) once seen in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from companion import frames
from companion.control import TrajectoryPoint
from companion.follow_monitor import FollowMonitor
from companion.link import AutopilotProfile, VehicleInfo, mavlink
from companion.runtime.phase import Phase
from companion.state import VehicleState
from companion.telemetry_gate import PASS
from companion.vehicle import Vehicle


class Verdict(Enum):
    """What a judgement means for the flight."""

    DISTRUST = "distrust"
    """The vehicle does not obey: never fly on it again."""
    LANDED = "landed"
    """The vehicle disarmed itself on the ground in the landing: the flight is over."""
    LEFT_MODE = "left mode"
    """The vehicle left the control mode: it is in charge, the companion stops."""


@dataclass(frozen=True)
class Judgement:
    """A :class:`Verdict` with the failsafe's kind and detail."""

    verdict: Verdict
    kind: str
    detail: str


def disobedience(
    state: VehicleState, ref: TrajectoryPoint, max_tilt_rad: float, max_tracking_error_m: float
) -> Judgement | None:
    """Airborne: the vehicle is where the commands take it (not tilted beyond
    ``max_tilt_rad``, within ``max_tracking_error_m`` of the reference), else why not."""
    roll, pitch, _ = state.euler_rad.tolist()
    tilt = math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))
    if tilt > max_tilt_rad:
        return Judgement(
            Verdict.DISTRUST,
            "not following commands",
            f"tilt {math.degrees(tilt):.0f} deg beyond {math.degrees(max_tilt_rad):.0f}",
        )
    error = math.dist(state.pos_nwu_m.tolist(), ref.pos_nwu_m.tolist())
    if error > max_tracking_error_m:
        return Judgement(
            Verdict.DISTRUST,
            "not following commands",
            f"{error:.2f} m from the reference (at most {max_tracking_error_m:g} m)",
        )
    return None


class ObedienceWatch:
    """Judges each fresh report of the vehicle once (heartbeats, EXTENDED_SYS_STATE, the
    setpoint echoes) against what the companion asks of it."""

    def __init__(self, nominal: Vehicle, follow: FollowMonitor, motors: bool) -> None:
        self.nominal = nominal
        self.follow = follow
        self.motors = motors
        self._sys_states_judged = 0
        self._heartbeat_judged: tuple[int, bool] | None = None
        self.armed_seen = False
        """Seen armed while airborne."""
        self.seen_in_charge = False
        """Seen in the control mode (OFFBOARD, GUIDED)."""

    def judge(
        self,
        vehicle: VehicleInfo,
        profile: AutopilotProfile,
        phase: Phase,
        airborne: bool,
        touched_down: bool,
    ) -> Judgement | None:
        """What the vehicle's reports since the last call say; ``touched_down``: the landing
        has seen the vehicle on the ground."""
        if vehicle.sys_states != self._sys_states_judged:
            self._sys_states_judged = vehicle.sys_states
            if (
                phase is Phase.TRAJECTORY
                and vehicle.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
            ):
                return Judgement(
                    Verdict.DISTRUST,
                    "landed",
                    "the vehicle reports on the ground during the trajectory",
                )
        in_charge = profile.in_charge(vehicle.base_mode, vehicle.custom_mode)
        judgement = self._echoes(vehicle, in_charge) if airborne else None
        vehicle.motor_echoes.clear()
        vehicle.attitude_echoes.clear()
        if judgement is not None:
            return judgement
        # The mode changes only with a heartbeat: judge it once per heartbeat and phase kind.
        seen = (vehicle.heartbeats, airborne)
        if seen == self._heartbeat_judged:
            return None
        self._heartbeat_judged = seen
        judgement = self._armed(vehicle.armed, phase, airborne, touched_down)
        if judgement is not None:
            return judgement
        if self.seen_in_charge and not in_charge and airborne:
            mode = profile.control_mode
            return Judgement(Verdict.LEFT_MODE, f"{mode.lower()} lost", f"the vehicle left {mode}")
        if in_charge:
            self.seen_in_charge = True
        return None

    def _armed(
        self, armed: bool, phase: Phase, airborne: bool, touched_down: bool
    ) -> Judgement | None:
        """Airborne, a vehicle seen armed that reports disarmed was disarmed by someone else
        (or by its own failsafe): nothing the companion sends flies it any more. In the
        landing, on the ground, it is the vehicle's own auto-disarm: landed."""
        if armed:
            self.armed_seen = self.armed_seen or airborne
            return None
        if not (airborne and self.armed_seen):
            return None
        if phase is Phase.LANDING and touched_down:
            return Judgement(
                Verdict.LANDED, "disarmed", "the vehicle disarmed itself on the ground"
            )
        return Judgement(Verdict.DISTRUST, "disarmed", "the vehicle reports disarmed while flying")

    def _echoes(self, vehicle: VehicleInfo, in_charge: bool) -> Judgement | None:
        """The vehicle's echoes of the setpoints it flies since the last call, each judged
        (see :class:`~companion.follow_monitor.FollowMonitor`): a judgement when they say it
        flies someone else's setpoints, or its motor outputs are off. On the motor path the
        ATTITUDE_TARGETs are judged too, while the heartbeat says the vehicle is in the
        control mode (in its own modes it targets attitudes of its own)."""
        follow = self.follow
        verdict = PASS
        if self.motors:
            for t_s, pwm in vehicle.motor_echoes:
                commands = self.nominal.normalized_from_pwm(np.array(pwm)).tolist()
                whole_us = all(float(p).is_integer() for p in pwm)
                verdict = follow.reported_motors(commands, t_s, whole_us)
                if not verdict.ok:
                    break
            if verdict.reason.startswith("motor outputs off"):
                return Judgement(
                    Verdict.DISTRUST, "disarmed", "the vehicle's motor outputs are off while flying"
                )
            for t_s, q_ned_frd, _thrust in vehicle.attitude_echoes if in_charge else ():
                if not verdict.ok:
                    break
                q = frames.quat_ned_frd_to_nwu_flu(np.array(q_ned_frd)).tolist()
                verdict = follow.reported_target(q, t_s)
        else:
            for t_s, q_ned_frd, thrust in vehicle.attitude_echoes:
                q = frames.quat_ned_frd_to_nwu_flu(np.array(q_ned_frd)).tolist()
                verdict = follow.reported_attitude(q, thrust, t_s)
                if not verdict.ok:
                    break
        if verdict.ok:
            return None
        return Judgement(Verdict.DISTRUST, "not following commands", verdict.reason)

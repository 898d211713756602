"""The phases in the air: take-off, the trajectory, hold and landing.

:class:`AirbornePhases` plans each phase's reference when the flight enters it (the take-off
from where the vehicle stands, the trajectory yawed to match, the brake of a hold, the landing
descent to the ground it took off from) and, per phase, one small handler that says at a
control tick whether the phase is over and what comes next, as a
:data:`companion.runtime.phase.Step` (the runtime applies it on its one transition path):
take-off ends in the trajectory (handing the take-off to the flight law once clear of the
ground), the trajectory and a hold in the landing, the landing in DISARMING at touch-down or,
when none comes, in the vehicle's own landing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from companion.control import Controller, Trajectory, TrajectoryPoint
from companion.link import VehicleInfo, mavlink
from companion.runtime.config import FlightConfig
from companion.runtime.laws import FlightLaws
from companion.runtime.phase import Go, Land, Phase, Step, VehicleLand
from companion.runtime.references import (
    Brake,
    ReferenceFollower,
    at_rest,
    landing_descent,
    yaw_shifted,
)
from companion.state import VehicleState
from companion.takeoff import Takeoff

LANDED_ALTITUDE_M = 0.08
LANDED_SPEED_M_S = 0.15
LANDED_CONFIRM_S = 0.3


class AirbornePhases:
    """The airborne phases' references and ends (see the module docstring)."""

    def __init__(
        self,
        config: FlightConfig,
        trajectory: Trajectory,
        references: ReferenceFollower,
        laws: FlightLaws,
    ) -> None:
        self.config = config
        self.trajectory = trajectory
        self.references = references
        self.laws = laws
        self.ground: VehicleState | None = None
        """The state the vehicle took off from (the landing's target height)."""
        self.takeoff: Takeoff | None = None
        self._yaw_shift_rad = 0.0
        self.landed_since: float | None = None
        """Vehicle time (s) since which the landing looks touched down; None in the air."""
        # each phase's check at a control tick, before the control
        self._before_control: dict[Phase, Callable[[VehicleState], Step]] = {
            Phase.TAKEOFF: self._takeoff_step,
            Phase.TRAJECTORY: self._trajectory_step,
            Phase.HOLD: self._hold_step,
        }

    # ----- entries ------------------------------------------------------------------------------

    def take_off(self, state: VehicleState) -> Takeoff:
        """TAKEOFF's entry: the climb from ``state`` to the trajectory's start, on the
        take-off law."""
        cfg = self.config
        takeoff = Takeoff.plan(
            state.pos_nwu_m, float(state.euler_rad[2]), self.trajectory.sample(0.0),
            cfg.takeoff_speed_m_s, cfg.takeoff_min_s, cfg.settle_s,
        )  # fmt: skip
        self.takeoff = takeoff
        self.ground = state
        self._yaw_shift_rad = takeoff.yaw_shift_rad
        self.references.follow(takeoff.sample, state.t_s, takeoff.duration_s)
        self.laws.start_takeoff()
        return takeoff

    def fly_trajectory(self, t_s: float) -> None:
        """TRAJECTORY's entry at ``t_s``: the trajectory, yawed as the take-off started it."""
        fn = yaw_shifted(self.trajectory, self._yaw_shift_rad)
        self.references.follow(fn, t_s, float(self.trajectory.duration_s))
        self.laws.start_trajectory()

    def _current_ref_point(self, t_s: float, last: VehicleState | None) -> TrajectoryPoint:
        if self.references.fn is not None:
            return self.references.at(t_s)
        assert last is not None
        return at_rest(last)

    def hold(self, t_s: float, last: VehicleState | None) -> None:
        """HOLD's entry at ``t_s``: brake from the reference (or from ``last`` at rest)."""
        brake = Brake(self._current_ref_point(t_s, last), self.config.brake_s)
        self.references.follow(brake.sample, t_s, self.config.brake_s + self.config.hold_s)

    def land(self, t_s: float, last: VehicleState | None, controller: Controller | None) -> bool:
        """LANDING's entry at ``t_s``: the descent to the take-off's ground on ``controller``
        (None: the landing law); False (nothing planned) before any take-off."""
        if self.ground is None:
            return False
        cfg = self.config
        ground_z = float(self.ground.pos_nwu_m[2]) - cfg.land_below_ground_m
        fn, duration = landing_descent(
            self._current_ref_point(t_s, last), ground_z, cfg.brake_s, cfg.descent_speed_m_s
        )
        self.references.follow(fn, t_s, duration)
        self.laws.current = controller or self.laws.landing_law()
        self.landed_since = None
        return True

    # ----- the ends -----------------------------------------------------------------------------

    def before_control(self, phase: Phase, state: VehicleState) -> Step:
        """At a control tick on ``state``, before the control: is ``phase`` over?"""
        step = self._before_control.get(phase)
        return None if step is None else step(state)

    def _takeoff_step(self, state: VehicleState) -> Step:
        t = state.t_s
        references = self.references
        if t >= references.end_s:
            return Go(Phase.TRAJECTORY)
        laws = self.laws
        takeoff = self.takeoff
        if (
            laws.flight is None
            and takeoff is not None
            and takeoff.flight_law_takes_over(t - references.t0_s, state.pos_nwu_m)
        ):
            laws.start_flight_law()
        return None

    def _trajectory_step(self, state: VehicleState) -> Step:
        if state.t_s >= self.references.end_s:
            self.laws.identified = self.laws.estimate()
            return Land()
        return None

    def _hold_step(self, state: VehicleState) -> Step:
        if state.t_s >= self.references.end_s:
            return Land(self.laws.current)
        return None

    def landing_step(self, state: VehicleState, vehicle: VehicleInfo | None) -> Step:
        """LANDING's check after the control: DISARMING once touched down (the vehicle says
        so, or low and slow at the end of the descent) for :data:`LANDED_CONFIRM_S`; the
        vehicle's own landing when no touch-down came within the timeout."""
        assert self.ground is not None
        t = state.t_s
        references = self.references
        on_ground = vehicle is not None and (
            vehicle.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        )
        low = abs(state.pos_nwu_m[2] - self.ground.pos_nwu_m[2]) < LANDED_ALTITUDE_M
        slow = float(np.linalg.norm(state.vel_nwu_m_s)) < LANDED_SPEED_M_S
        descended = t >= references.end_s - 0.25 * (references.end_s - references.t0_s)
        if descended and (on_ground or (low and slow)):
            if self.landed_since is None:
                self.landed_since = t
            if t - self.landed_since >= LANDED_CONFIRM_S:
                return Go(Phase.DISARMING)
        else:
            self.landed_since = None
        if t > references.end_s + self.config.land_timeout_s:
            return VehicleLand("landing timeout", "no touchdown detected")
        return None

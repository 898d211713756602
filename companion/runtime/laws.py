"""Which control law flies, phase by phase: the controllers' life cycle in a flight.

The take-off law flies the nominal belief; the flight law (adaptive, or fed with the
vehicle's motor outputs on the attitude path) takes the climb over once airborne and flies
the trajectory; the landing law flies what was identified, when it is healthy; after an
identification failsafe the nominal law flies. The take-off and flight laws are built before
the loop starts (the first build of a law can take a large fraction of a second).
"""

from __future__ import annotations

from collections.abc import Callable

from companion.control import Controller, ControlOutput, ParameterEstimate, TrajectoryPoint
from companion.runtime.finite import estimate_is_finite, output_is_finite
from companion.runtime.motor_feed import MotorOutputFeed
from companion.state import VehicleState
from companion.vehicle import Vehicle, VehicleFileError

ControllerFactory = Callable[[Vehicle, bool], Controller]
"""Builds a controller on a vehicle belief; the bool asks for the adaptive variant."""


class FlightLaws:
    """The laws of one flight and what they identified.

    Attributes:
        current: the law flying now (None before take-off).
        flight: the flight law, once built (None again after an identification failsafe).
        identified: the last estimate taken from the flight law (None before one).
        error: what made the last :meth:`control` fail.
    """

    def __init__(
        self,
        nominal: Vehicle,
        factory: ControllerFactory,
        adaptive: bool,
        motor_feed: MotorOutputFeed,
    ) -> None:
        self.nominal = nominal
        self.factory = factory
        self.adaptive = adaptive
        self.motor_feed = motor_feed
        self.current: Controller | None = None
        self.flight: Controller | None = None
        self.identified: ParameterEstimate | None = None
        self.error = ""
        self._prebuilt: dict[str, Controller] = {}

    def prebuild(self) -> None:
        """Build the take-off and flight laws before the loop starts: the first build of a
        law can take a large fraction of a second (imports, gain design), which in the loop
        would stall a lock-step vehicle and count as an overrun against a real one."""
        try:
            self._prebuilt = {
                "takeoff": self.factory(self.nominal, False),
                "flight": self.factory(self.nominal, self.adaptive),
            }
        except Exception:  # built again when needed, where a failure is reported as before
            self._prebuilt = {}

    def prebuilt_flight_law(self, controller: Controller) -> None:
        """The flight law to fly, built ahead (the motor outputs decided which)."""
        self._prebuilt["flight"] = controller

    def _take_prebuilt(self, which: str) -> Controller | None:
        return self._prebuilt.pop(which, None)

    def nominal_law(self) -> Controller:
        """A law on the nominal belief, without identification."""
        return self.factory(self.nominal, False)

    def start_takeoff(self) -> None:
        """The take-off law flies."""
        self.current = self._take_prebuilt("takeoff") or self.nominal_law()

    def start_flight_law(self) -> None:
        """Hand the climb to the flight law once airborne: the paper identifies at take-off,
        so the trajectory starts on identified parameters rather than on the nominal ones."""
        self.flight = self._take_prebuilt("flight") or self._build_flight_law()
        self.current = self.flight

    def start_trajectory(self) -> None:
        """The flight law flies the trajectory (built now if it has not taken over yet)."""
        if self.flight is None:
            self.start_flight_law()
        self.current = self.flight

    def _build_flight_law(self) -> Controller:
        """The flight law: fed with the reported motor outputs when they are used."""
        kind = self.motor_feed.kind
        if kind is not None and self.motor_feed.applied_factory is not None:
            return self.motor_feed.applied_factory(self.nominal, kind)
        return self.factory(self.nominal, self.adaptive)

    def landing_law(self) -> Controller:
        """A law on the identified belief when it is healthy and finite, else the nominal."""
        est = self.identified
        if est is not None and est.healthy and estimate_is_finite(est):
            try:
                return self.factory(self.nominal.with_body(est.mass_kg, est.inertia_kg_m2), False)
            except VehicleFileError:
                pass
        return self.nominal_law()

    def fall_back_to_nominal(self, identified: ParameterEstimate | None = None) -> None:
        """The identification failsafe: the nominal law flies, the flight law is dropped;
        ``identified``, when given, is kept as what was identified."""
        if identified is not None:
            self.identified = identified
        self.current = self.nominal_law()
        self.flight = None

    def control(
        self, controller: Controller, state: VehicleState, ref: TrajectoryPoint
    ) -> tuple[ControlOutput, ParameterEstimate] | None:
        """One update; None when the law raised or gave a non-finite command (the reason
        in :attr:`error`)."""
        try:
            out = controller.update(state, ref)
            est = controller.estimate()
        except Exception as exc:  # a failing control law must not stop the setpoints
            self.error = f"{type(exc).__name__}: {exc}"
            return None
        if not output_is_finite(out):
            self.error = "non-finite command"
            return None
        return out, est

    def estimate(self) -> ParameterEstimate | None:
        """The flight law's identifier's own estimate (it may not be adopted by the law yet)
        when finite, else the last one taken."""
        if self.flight is None:
            return self.identified
        est = self.flight.identified()
        return est if estimate_is_finite(est) else self.identified

    def feed_motor_outputs(self, controller: Controller, t_s: float) -> bool:
        """The periods the motor outputs cover now, to the flight law's identifier; True
        when the outputs stopped (said once)."""
        flight = controller if controller is self.flight else None
        try:
            return self.motor_feed.feed(flight, t_s)
        except Exception as exc:  # reported through the identifier failsafe
            self.error = f"motor-output identification: {exc}"
            self.motor_feed.stop()
            return False

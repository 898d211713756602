"""The attitude path's motor outputs: which report to identify from, and the feed of the
flight law's identifier with them.

On the attitude path the companion does not command the motors, so it asks for the stack's
report of its mixer's outputs (PX4 ACTUATOR_OUTPUT_STATUS, ArduPilot SERVO_OUTPUT_RAW, at
``motor_output_rate_hz``), counts them while it streams before arming, and when they come
at least at :data:`MIN_MOTOR_OUTPUT_RATE_HZ` flies a flight law whose identifier is fed
with them (:mod:`companion.motor_outputs`: PWM through the nominal motor curves, buffered
states paired with each output's timestamp): the whole rigid body is identified. Otherwise
it says so once and identifies the mass only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from companion.control import Controller, ControlOutput
from companion.link import MOTOR_REPORT_KINDS, MotorReport
from companion.motor_outputs import MotorOutputAligner, MotorOutputModel
from companion.runtime.config import (
    MOTOR_OUTPUTS_AUTO,
    MOTOR_OUTPUTS_OFF,
    MOTOR_OUTPUTS_PWM,
    MOTOR_OUTPUTS_RPM,
    OUTPUT_ATTITUDE,
    FlightConfig,
)
from companion.state import VehicleState
from companion.vehicle import Vehicle

AppliedControllerFactory = Callable[[Vehicle, str], Controller]
"""Builds the adaptive flight law whose identifier the runtime feeds with the vehicle's
reported motor outputs of the given kind (``pwm`` or ``rpm``; see
:meth:`companion.adaptive.AdaptiveController.observe`)."""

MIN_MOTOR_OUTPUT_RATE_HZ = 20.0
"""Motor outputs slower than this say too little about the rate loop's torques: the
attitude path then identifies the mass only."""
MOTOR_OUTPUT_STALE_S = 1.0
"""Motor outputs this much older than the state (vehicle clock) have stopped: said once."""


FAST_MOTOR_OUTPUT_RATE_HZ = 45.0
"""PWM outputs this fast (a 50 Hz stream measures a little under 50) are preferred to rotor
speeds: with the periods between reports reconstructed from the rate loop's inputs
(:class:`companion.motor_outputs.InterSampleFit`) both meet the targets at 50 Hz, but the
speeds' whole rpm cost the paper vehicle (k1/k2 = 5 m) up to 1.2 % on a principal moment
against PWM's 0.3 % (docs/companion.md, the attitude-path benchmark)."""


RPM_MESSAGE = "ESC_STATUS"
"""The report of measured rotor speeds (rpm); the others carry the mixer's PWM."""


def report_kind(message: str) -> str:
    """``rpm`` or ``pwm``: what the motor-output report ``message`` carries, as the link
    reads it (:data:`companion.link.MOTOR_REPORT_KINDS`)."""
    return MOTOR_REPORT_KINDS[message]


def choose_motor_outputs(
    rates_hz: dict[str, float], source: str = MOTOR_OUTPUTS_AUTO
) -> tuple[str, str] | None:
    """(message, kind) to identify from, given each motor-output message's rate; None when
    none of ``source`` comes at :data:`MIN_MOTOR_OUTPUT_RATE_HZ`.

    ``source`` auto takes PWM from :data:`FAST_MOTOR_OUTPUT_RATE_HZ`, else the rotor speeds,
    else slower PWM; ``pwm`` or ``rpm`` only that kind (the fastest of it)."""
    usable = {
        m: r
        for m, r in rates_hz.items()
        if r >= MIN_MOTOR_OUTPUT_RATE_HZ and source in (MOTOR_OUTPUTS_AUTO, report_kind(m))
    }
    if not usable:
        return None
    pwm = {m: r for m, r in usable.items() if m != RPM_MESSAGE}
    best_pwm = max(pwm, key=pwm.__getitem__) if pwm else None
    if best_pwm is not None and pwm[best_pwm] >= FAST_MOTOR_OUTPUT_RATE_HZ:
        return best_pwm, MOTOR_OUTPUTS_PWM
    if RPM_MESSAGE in usable:
        return RPM_MESSAGE, MOTOR_OUTPUTS_RPM
    assert best_pwm is not None
    return best_pwm, MOTOR_OUTPUTS_PWM


class MotorOutputFeed:
    """The motor outputs of one flight: counted while streaming before arming, then (when
    they come fast enough and the law can take them) paired with the states and fed to the
    flight law's identifier. ``say`` prints one line of news."""

    def __init__(
        self,
        nominal: Vehicle,
        config: FlightConfig,
        applied_factory: AppliedControllerFactory | None,
        say: Callable[[str], None],
    ) -> None:
        self.nominal = nominal
        self.applied_factory = applied_factory
        self.say = say
        self.source = config.motor_outputs
        """What the user asked for: auto, pwm or rpm (off: nothing is watched)."""
        self.watching = (
            config.output == OUTPUT_ATTITUDE
            and config.adaptive
            and config.motor_outputs != MOTOR_OUTPUTS_OFF
        )
        """Counting the reports to judge their rate (before arming)."""
        self.aligner: MotorOutputAligner | None = None
        """Pairs states and reports once the outputs are used; None otherwise."""
        self.message = ""
        self.info: dict[str, Any] | None = None
        """What was decided, for the report (None before the decision)."""
        self.stopped = False
        """The outputs stopped during the flight (said once)."""
        # per motor-output message seen while streaming before arming: (count, first, last t)
        self._seen: dict[str, tuple[int, float, float]] = {}

    @property
    def active(self) -> bool:
        """Reports are wanted: being counted or fed."""
        return self.watching or self.aligner is not None

    @property
    def kind(self) -> str | None:
        """``pwm`` or ``rpm`` once the outputs are used, else None."""
        return None if self.aligner is None else self.aligner.kind

    def take(self, reports: list[MotorReport], states: list[VehicleState], counting: bool) -> None:
        """Buffer the states and reports for the identifier, or (``counting``, while
        streaming before arming) count the reports to judge their rate."""
        aligner = self.aligner
        if aligner is not None:
            for st in states:
                aligner.add_state(st.t_s, st)
            for r in reports:
                if r.message == self.message:
                    aligner.add_report(r.t_s, r.values)
            return
        if not counting:
            return
        seen = self._seen
        for r in reports:
            n, t0, t1 = seen.get(r.message, (0, r.t_s, r.t_s))
            seen[r.message] = (n + 1, min(t0, r.t_s), max(t1, r.t_s))

    def decide(self) -> Controller | None:
        """After streaming before arming: the flight law that identifies from the motor
        outputs if they come fast enough, else None (said once: the mass only)."""
        self.watching = False
        rates = {
            message: ((n - 1) / (t1 - t0) if n >= 2 and t1 > t0 else 0.0)
            for message, (n, t0, t1) in self._seen.items()
        }
        choice = choose_motor_outputs(rates, self.source)
        self.info = {"source": self.source, "rates_hz": rates, "used": False}
        if choice is None or self.applied_factory is None:
            if choice is not None:
                why = "the controller cannot take them"
            else:
                came = ", ".join(f"{m} at {r:.0f} Hz" for m, r in rates.items()) or "none came"
                wanted = "none" if self.source == MOTOR_OUTPUTS_AUTO else f"no {self.source}"
                why = f"{wanted} at {MIN_MOTOR_OUTPUT_RATE_HZ:g} Hz or more ({came})"
            self.say(f"motor outputs not used: {why}; identifying the mass only")
            return None
        message, kind = choice
        try:
            flight = self.applied_factory(self.nominal, kind)
        except Exception as exc:  # a law that cannot be built so: mass only, as without
            self.say(f"motor outputs not used: {type(exc).__name__}: {exc}; mass only")
            return None
        self.aligner = MotorOutputAligner(MotorOutputModel(self.nominal), kind)
        self.message = message
        self.info.update(used=True, kind=kind, message=message, rate_hz=rates[message])
        self.say(
            f"motor outputs: {message} at {rates[message]:.0f} Hz ({kind}); "
            "identifying mass and inertia from them"
        )
        return flight

    def feed(self, controller: Controller | None, t_s: float) -> bool:
        """The periods the motor outputs cover now, to ``controller``'s identifier (None:
        the nominal take-off law, which does not identify). True when the outputs have just
        been found stopped (said once)."""
        aligner = self.aligner
        assert aligner is not None
        ready = aligner.take_ready()
        latest = aligner.latest_report_s
        stopped_now = False
        if not self.stopped and (latest is None or t_s - latest > MOTOR_OUTPUT_STALE_S):
            self.stopped = stopped_now = True
            last = "none yet" if latest is None else f"the last at {latest:.3f} s"
            self.say(f"motor outputs stopped at {t_s:.3f} s ({last}): "
                     "identification waits for them")  # fmt: skip
        if controller is None:
            return stopped_now
        observe = controller.observe  # type: ignore[attr-defined]
        for s in ready:
            observe(s.state, s.torque_flu_n_m, s.thrust_n, s.omega_rad_s, s.torque_known)
        return stopped_now

    def sent(self, state: VehicleState, out: ControlOutput) -> None:
        """The setpoint ``out`` sent for ``state``: what the flight controller's loops act
        on, for the periods between sparse reports (:meth:`MotorOutputAligner.add_inputs`)."""
        if self.aligner is not None:
            self.aligner.add_inputs(
                state.t_s, state.euler_rad, state.rate_flu_rad_s, out.attitude_target_nwu_flu,
                out.rate_target_flu_rad_s, out.thrust_n,
            )  # fmt: skip

    def stop(self) -> None:
        """Identification from the outputs ends (it failed)."""
        self.aligner = None

    def fill(self, report: Any) -> None:
        """The decision and the pairing counts into the report."""
        if self.info is None:
            return
        info = dict(self.info)
        if self.aligner is not None:
            info.update(
                paired=self.aligner.paired,
                dropped=self.aligner.dropped,
                reports=self.aligner.reports,
            )
        report.extra["motor_outputs"] = info

"""Adaptive control (section 4.4): a control law flying on the parameters identified on-line.

:class:`AdaptiveController` wraps either law (inverse dynamics or state feedback). Each update
it first feeds the identifier (:mod:`companion.identification`) with the state measured now
and the wrench and rotor speeds the motors were commanded in the previous period, i.e. the
applied command after saturation, then adopts the identified parameters when they are
trustworthy, then runs the law:

- the mass is identified within a few control periods from the vertical equation (the
  identifier keeps a running estimate between RLS iterations); it is adopted every period
  once ``mass_min_samples`` periods have entered the regression and its estimated relative
  standard deviation is below ``adopt_relative_std``, or earlier when it differs from the
  belief flown by more than ``adopt_significance`` standard deviations (the belief is then
  known to be worse): a wrong mass is what spoils tracking first (a height error until it
  is corrected);
- the inertia is adopted at an RLS iteration, from the ``inertia_min_iterations``-th on, in
  two groups (:data:`INERTIA_GROUPS`): the roll-pitch block (Ix, Ixy, Iy) and the yaw row
  (Ixz, Iyz, Iz), each once its entries' relative standard deviations are below
  ``adopt_relative_std``. A climb and a hover excite roll and pitch but hardly yaw, so Iz is
  identified only once the vehicle yaws; waiting for it to fly a correct roll-pitch inertia
  cost the state feedback 1.45x its perfect-parameter tracking (x650, still air, +80 %). Until
  each group has been adopted once, the open window's provisional estimate
  (:meth:`companion.identification.Identifier.provisional_inertia`) is also tried every
  :data:`PROVISIONAL_PERIODS` periods, so that the first yaw is not flown on the wrong Iz
  until the next iteration;
- before adoption, and after the identifier has been frozen by a guard, the law flies on
  the last adopted belief (at first the nominal one);
- the law is re-parametrised when the belief moved by more than ``redesign_threshold``
  (relative, per block): the inverse dynamics law takes the new M and I directly (cheap);
  the state feedback law takes them into its feed-forward at once and re-designs its gains
  (a Riccati solve) beyond its own tolerance. A law that declares ``costly_redesign`` has
  small moves paced: they wait at least ``redesign_interval_s`` (a move above ten times
  the threshold is taken at once).

``mass_only=True`` identifies the mass only: the attitude path, where the companion does not
command the torques and the inertia cannot be identified from its own commands.

``applied_input=True``: the identifier is not fed from the law's own commands but by the
caller, through :meth:`AdaptiveController.observe`, with the command the vehicle reports it
applied (the attitude path with the flight controller's motor outputs,
:mod:`companion.motor_outputs`); :meth:`update` then adopts nothing itself and runs the law.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from companion.control import ControlLaw, ControlOutput, ParameterEstimate, TrajectoryPoint
from companion.identification import Identifier, IdentifierConfig
from companion.model import state_kinematics
from companion.state import VehicleState
from companion.vehicle import Vehicle

PROVISIONAL_PERIODS = 25
"""Until an identified inertia is first adopted, the open window's provisional estimate
(:meth:`companion.identification.Identifier.provisional_inertia`) is tried every this many
control periods (0.1 s at 250 Hz) between the RLS iterations."""


INERTIA_GROUPS = ((0, 1, 3), (2, 4, 5))
"""The inertia's entries (Phi's indices: Ix, Ixy, Ixz, Iy, Iyz, Iz) adopted together: the
roll-pitch block (Ix, Ixy, Iy) and the yaw row (Ixz, Iyz, Iz). A take-off's climb and hover
excite roll and pitch (gusts, position holding) long before the first yaw identifies Iz, and
flying the first moments of a manoeuvre on a wrong roll-pitch inertia is what costs tracking
(the state feedback's gains and torque feed-forward); so each group is adopted once its own
entries are identified."""
_ENTRY_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


OUTPUTS_KEPT = 8
"""Outputs remembered for :meth:`AdaptiveController.flew` (a late answer leaves the one
before flying for a cycle or two)."""


def _positive_definite(inertia: np.ndarray) -> bool:
    (a, b, c), (_, d, e), (_, _, f) = inertia.tolist()
    det = a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)
    return a > 0.0 and a * d - b * b > 0.0 and det > 0.0


class AdaptiveController:
    """Identification plus a control law; implements :class:`companion.control.AdaptiveControl`.

    Args:
        inner: the law (:class:`companion.control.ControlLaw`).
        nominal: the initial belief (the identifier starts from it).
        identifier: identifier settings (defaults: the paper's lambda and P0).
        mass_only: identify M only.
        adopt_relative_std: adopt a block when its relative standard deviation is below this.
        redesign_threshold: re-parametrise the law when a block moved by more than this.
        mass_min_samples: periods in the mass regression before the mass may be adopted.
        inertia_min_iterations: RLS iterations before the inertia may be adopted.
        redesign_interval_s: pacing of small moves for a law with ``costly_redesign``.
        adopt_significance: adopt the mass early when it differs from the belief flown by
            more than this many of its estimated standard deviations.
        applied_input: the caller feeds the identifier (:meth:`observe`); :meth:`update`
            only runs the law.
    """

    def __init__(
        self,
        inner: ControlLaw,
        nominal: Vehicle,
        identifier: IdentifierConfig | None = None,
        mass_only: bool = False,
        adopt_relative_std: float = 0.02,
        redesign_threshold: float = 0.001,
        mass_min_samples: int = 3,
        inertia_min_iterations: int = 1,
        redesign_interval_s: float = 0.5,
        adopt_significance: float = 3.0,
        applied_input: bool = False,
    ) -> None:
        cfg = identifier or IdentifierConfig()
        if mass_only and not cfg.mass_only:
            cfg = replace(cfg, mass_only=True)
        self.inner = inner
        self.identifier = Identifier(nominal, cfg)
        self.adopt_relative_std = float(adopt_relative_std)
        self.redesign_threshold = float(redesign_threshold)
        self._mass = float(nominal.mass_kg)
        self._inertia = np.array(nominal.inertia_kg_m2, dtype=float)
        self._last: ControlOutput | None = None
        self._last_omega = list(inner.omega_rad_s)
        # the last outputs with their rotor speeds, by the time of the state each answered
        self._outputs: deque[tuple[float, ControlOutput, list[float]]] = deque(maxlen=OUTPUTS_KEPT)
        self.redesigns = 0
        self.mass_min_samples = int(mass_min_samples)
        self.inertia_min_iterations = int(inertia_min_iterations)
        self.redesign_interval_s = float(redesign_interval_s)
        self.adopt_significance = float(adopt_significance)
        # a law whose re-parametrisation is expensive (a Riccati solve) says so
        self._costly = bool(inner.costly_redesign)
        self._last_redesign_t = -float("inf")
        # the state's kinematics computed once for the identifier and the law, when both
        # take them on the same drag coefficients
        self._kin_drag = tuple(self.identifier.drag_coefficients)
        self._shares_kinematics = tuple(inner.drag_coefficients) == self._kin_drag
        self._t = 0.0
        self.applied_input = bool(applied_input)
        self._identified_groups: set[int] = set()
        # the provisional estimate is tried until every group has been adopted once
        self._provisional = not self.identifier.config.mass_only

    def observe(
        self,
        state: VehicleState,
        torque_flu_n_m: Any,
        thrust_n: float,
        omega_rad_s: list[float],
        rotation_known: bool = True,
    ) -> bool:
        """Feed the identifier one period the vehicle reports (``state`` at the period's end,
        the wrench and rotor speeds applied over it), then adopt; True when an RLS
        iteration ran. For ``applied_input``; the periods come in time order.
        ``rotation_known`` False: the period's torques are not known, only its thrust
        (:meth:`companion.identification.Identifier.update`)."""
        ident = self.identifier
        if not ident.healthy:
            return False
        self._t = float(state.t_s)
        ran = ident.update(state, torque_flu_n_m, thrust_n, omega_rad_s, rotation_known)
        if ident.healthy:
            self._adopt(ran)
        return ran

    def update(self, state: VehicleState, ref: TrajectoryPoint) -> ControlOutput:
        """Identify from the last applied command, adopt, then run the law."""
        last = self._last
        self._t = float(state.t_s)
        inner = self.inner
        kin = None
        if last is not None and not self.applied_input:
            ident = self.identifier
            if ident.healthy:
                # the state's trigonometry, rotation and drag once for the identifier and
                # the law (when both use the same drag coefficients)
                try:
                    kin = state_kinematics(state, self._kin_drag)
                except ValueError:  # an infinite angle: the identifier reports it
                    kin = None
                ran = ident.update_kinematics(
                    state.t_s, kin, last.floats[0:3], last.thrust_n, self._last_omega
                )
                if ident.healthy:
                    self._adopt(ran)
        if kin is not None and self._shares_kinematics:
            out = inner.update_kinematics(state, ref, kin)
        else:
            out = inner.update(state, ref)
        self._last = out
        self._last_omega = inner.omega_rad_s
        self._outputs.append((out.t_s, out, self._last_omega))
        return out

    def flew(self, stamp_s: float) -> bool:
        """The period that the next :meth:`update` ends was flown on the output that answered
        the state of vehicle time ``stamp_s``, not on the last one: a real-time vehicle
        whose cycle came before our last answer arrived flew an older command. The
        identifier pairs that period with it. True when that output is among the last
        :data:`OUTPUTS_KEPT`."""
        for t_s, out, omega in reversed(self._outputs):
            if t_s == stamp_s:
                self._last, self._last_omega = out, omega
                return True
        return False

    def _adopt(self, iteration_ran: bool) -> None:
        # plain floats: this runs every control period
        ident = self.identifier
        mass = self._mass
        if ident.mass_samples >= self.mass_min_samples:
            std = ident.mass_std_now
            identified = ident.mass_kg
            # adopt a precise estimate, or one that is significantly better than the belief
            # flown (a wrong belief at take-off: every period on it costs height)
            if std < self.adopt_relative_std or (
                abs(identified - mass) > self.adopt_significance * std * identified
            ):
                mass = identified
        dm = abs(mass - self._mass) / self._mass
        inertia = self._inertia
        di = 0.0
        candidate = None
        if iteration_ran:
            if not ident.config.mass_only and ident.iterations >= self.inertia_min_iterations:
                candidate = (ident.inertia_kg_m2, ident.relative_std())
        elif (
            self._provisional
            and ident.window_periods % PROVISIONAL_PERIODS == 0
            and ident.iterations + 1 >= self.inertia_min_iterations
        ):
            candidate = ident.provisional_inertia()
        if candidate is not None:
            # between iterations only the groups not identified yet
            inertia = self._adoptable(*candidate, only_new=not iteration_ran)
            if inertia is not self._inertia:
                di = float(np.linalg.norm(inertia - self._inertia) / np.linalg.norm(self._inertia))
        threshold = self.redesign_threshold
        if dm <= threshold and di <= threshold:
            return
        if (
            self._costly
            and max(dm, di) <= 10.0 * threshold
            and self._t - self._last_redesign_t < self.redesign_interval_s
        ):
            return
        self._mass, self._inertia = mass, inertia
        self.inner.set_parameters(mass, inertia)
        self._last_redesign_t = self._t
        self.redesigns += 1

    def _adoptable(
        self, identified: np.ndarray, rel: np.ndarray, only_new: bool = False
    ) -> np.ndarray:
        """The belief's inertia with each group of :data:`INERTIA_GROUPS` whose relative
        standard deviations are all below ``adopt_relative_std`` taken from ``identified``
        (``only_new``: of the groups not adopted before); the belief itself if there is
        none, or if the mix is not positive definite."""
        threshold = self.adopt_relative_std
        groups = [
            k
            for k, g in enumerate(INERTIA_GROUPS)
            if max(float(rel[i]) for i in g) < threshold
            and not (only_new and k in self._identified_groups)
        ]
        if not groups:
            return self._inertia
        if len(groups) == len(INERTIA_GROUPS):
            out = np.array(identified, dtype=float)
        else:
            out = self._inertia.copy()
            for k in groups:
                for i in INERTIA_GROUPS[k]:
                    r, c = _ENTRY_INDEX[i]
                    out[r, c] = out[c, r] = identified[r, c]
            if not _positive_definite(out):
                return self._inertia
        self._identified_groups.update(groups)
        self._provisional = len(self._identified_groups) < len(INERTIA_GROUPS)
        return out

    @property
    def omega_rad_s(self) -> list[float]:
        """Rotor speeds the law commanded last, rad/s."""
        return self.inner.omega_rad_s

    def set_parameters(self, mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        """Impose a belief (e.g. a failsafe back to nominal); identification carries on."""
        self._mass, self._inertia = float(mass_kg), np.array(inertia_kg_m2, dtype=float)
        self.inner.set_parameters(self._mass, self._inertia)

    def estimate(self) -> ParameterEstimate:
        """The belief flown now, with the identifier's P and health."""
        ident = self.identifier.estimate()
        return ParameterEstimate(
            mass_kg=self._mass,
            inertia_kg_m2=self._inertia.copy(),
            covariance=ident.covariance,
            healthy=ident.healthy,
        )

    def identified(self) -> ParameterEstimate:
        """The identifier's last good estimate (which may not be adopted yet)."""
        return self.identifier.estimate()

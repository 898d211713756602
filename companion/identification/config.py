"""Settings of the identifier and its error."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.errors import CompanionError

PAPER_FORGETTING = 0.95
PAPER_P0 = 1e5


class IdentificationError(CompanionError, ValueError):
    """Bad identifier settings or regression data of the wrong shape."""


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of :class:`Identifier` (defaults: the paper's lambda and P0).

    Attributes:
        forgetting: lambda of eq (16)-(17), per RLS iteration.
        p0: P0 = p0 * E (eq 19).
        update_period_s: one RLS iteration: the filtered regression of every control period
            in a window of this length, averaged into one block of normal equations
            (compressed to a square regressor, so eq (16)-(18) apply unchanged). With the
            paper's lambda = 0.95 the memory is about 20 iterations, i.e. 10 s at 0.5 s.
        filter_hz: corner of the regression filter H(s) = wf^2/(s + wf)^2, wf = 2 pi f.
        min_excitation_rotation: dead-zone on the trace of an iteration's averaged
            Gamma_rot^T Gamma_rot over the inertia's columns, (rad/s^2)^2.
        min_excitation_mass: dead-zone on an iteration's averaged sum(Gamma_M^2), (m/s^2)^2.
        running_mass_min_excitation: the same dead-zone for the running mass estimate
            between iterations. Lower: gravity excites the vertical equation from the first
            sample, only the regression filter's rise from rest delays the information, and
            adopting the estimate is guarded by its standard deviation
            (:attr:`Identifier.mass_std_now`); a wrong mass at take-off costs height every
            period it is flown.
        mass_only: identify M only (the attitude path, where torques are not known).
        motor_reaction_torque: include -dh/dt in the torque side.
        mass_band: estimates outside [M_nom / band, M_nom * band] are rejected as non-physical.
        inertia_band: likewise for trace(I).
        max_rejections: this many non-physical estimates in a row mark the identifier unhealthy.
        command_lag_s: time constant of the first-order lag between the commanded and the
            actual rotor speeds, modelled in the regression (the applied wrench is the period's
            mean of A omega^2 along the lag). None: the nominal vehicle file's
            ``time_constant_s`` (the companion's bench-measured belief); 0: no lag model (the
            commanded wrench is taken as applied).
        warmup_s: the regression starts this long after the first sample, once the lag
            model (which starts at the first command, as if the rotors were already there)
            has converged to the real rotors; about three motor time constants.
        horizontal_mass_rows: use the horizontal translational rows for M as well as the
            vertical one.
        identify_com_offset: identify the torques proportional to the thrust that the
            nominal geometry and curves leave out: the CoM's offset (x, y) from the nominal
            one and a yaw torque per newton of thrust (a thrust mismatch between the motors
            shows up as both).
        identify_yaw_coefficient: identify the relative error of the nominal k1.
        identify_thrust_mismatch: identify each motor's thrust error relative to the
            motors' mean (the mean itself is not separable from M and I).
        thrust_error_prior_std: the prior belief in those errors: 0 with this relative
            standard deviation, kept through the forgetting (None: no prior). The errors are
            seen through the products of inertia only (see :mod:`companion.identification`), so a
            short flight without it trades them against the products.
        k1_error_prior_std: the same for the relative k1 error (the scale a bench leaves:
            5 %). Where k1/k2 is large (the paper's 5 m) yaw torque and Iz are told apart
            only by the gyroscopic and reaction terms, and one eight without it traded them
            (Iz 1.4 % low on a seed); on a real propeller's ratio the data decide.
        com_offset_max_m: an identified CoM offset beyond this is rejected as non-physical
            (None: a quarter of the shortest motor arm of the nominal geometry).
        yaw_coefficient_band: an identified k1 outside [k1 / band, k1 * band] is rejected.
    """

    forgetting: float = PAPER_FORGETTING
    p0: float = PAPER_P0
    update_period_s: float = 0.5
    filter_hz: float = 2.0
    min_excitation_rotation: float = 1e-3
    min_excitation_mass: float = 1.0
    running_mass_min_excitation: float = 0.1
    mass_only: bool = False
    motor_reaction_torque: bool = True
    mass_band: float = 4.0
    inertia_band: float = 4.0
    max_rejections: int = 50
    command_lag_s: float | None = None
    warmup_s: float = 0.02
    horizontal_mass_rows: bool = True
    identify_com_offset: bool = True
    identify_yaw_coefficient: bool = True
    identify_thrust_mismatch: bool = True
    thrust_error_prior_std: float | None = 0.005
    k1_error_prior_std: float | None = 0.05
    com_offset_max_m: float | None = None
    yaw_coefficient_band: float = 2.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise IdentificationError(f"forgetting must be in (0, 1], got {self.forgetting}")
        for name in (
            "p0", "update_period_s", "filter_hz", "mass_band", "inertia_band",
            "yaw_coefficient_band",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise IdentificationError(f"{name} must be finite and > 0, got {value}")
        if self.mass_band <= 1.0 or self.inertia_band <= 1.0 or self.yaw_coefficient_band <= 1.0:
            raise IdentificationError(
                "mass_band, inertia_band and yaw_coefficient_band must be > 1"
            )
        com_max = self.com_offset_max_m
        if com_max is not None and not (math.isfinite(com_max) and com_max > 0.0):
            raise IdentificationError(f"com_offset_max_m must be finite and > 0, got {com_max}")
        lag = self.command_lag_s
        if lag is not None and not (math.isfinite(lag) and lag >= 0.0):
            raise IdentificationError(f"command_lag_s must be finite and >= 0, got {lag}")
        gate = self.running_mass_min_excitation
        if not (math.isfinite(gate) and gate >= 0.0):
            raise IdentificationError(f"running_mass_min_excitation must be >= 0, got {gate}")
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 0.0):
            raise IdentificationError(f"warmup_s must be finite and >= 0, got {self.warmup_s}")

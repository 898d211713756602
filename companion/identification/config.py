"""Settings of the identifier and its error."""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.errors import CompanionError
from companion.vehicle import Vehicle

PAPER_FORGETTING = 0.95
PAPER_P0 = 1e5
MASS_FORGETTING = 1.0
"""The mass block's lambda: none. The mass is a constant of the flight, and what limits its
estimate in the wind is the drag of the gusts, which the identifier cannot model (it does not
know the wind): a zero-mean force whose slow part (vertical gusts a few metres long, seconds
at the vehicle's airspeed) has the same signature as a mass error against gravity's constant
regressor. The estimate's error is that force's mean over the rows, so it is smallest when
every row counts alike; forgetting at the paper's 0.95 per 0.5 s gave the rows of the eight's
first seconds 40-60 % of the weight of its last and left more of the gusts in (one eight, 160
flights of the family: rms mass error 0.21 % -> 0.18 % on the paper's vehicle in light
turbulence, 15-18 % lower on every vehicle and both turbulences). A vehicle whose mass
changes in flight (a payload released) needs ``mass_forgetting`` < 1 to follow it."""
K1_PRIOR_STD_MIN = 1e-4
"""A k1 measured better than this (relative) is held to it: the prior then pins the k1
error without a weight that outgrows the data's by more than a float carries."""
WARMUP_LAG_TAUS = 3.0
"""The mass rows' default warm-up in time constants of the lag model: its start error (the
rotors taken at the first command) is then down to exp(-3) = 5 % of itself."""


class IdentificationError(CompanionError, ValueError):
    """Bad identifier settings or regression data of the wrong shape."""


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of :class:`Identifier` (defaults: the paper's lambda and P0).

    Attributes:
        forgetting: lambda of eq (16)-(17), per RLS iteration.
        mass_forgetting: lambda of the mass block alone, per RLS iteration (None:
            ``forgetting``); by default none (:data:`MASS_FORGETTING`).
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
        mass_warmup_s: the mass rows start this long after the first sample, their channels
            of the regression filter from rest then (what the filter kept of the earlier
            periods would carry the start error on), once the lag model has converged: its
            thrust error goes straight into M. The rows before give the running mass only,
            and are dropped from the window then (at most ``update_period_s`` after
            ``warmup_s``: later, the first iteration has taken them). None: :data:`WARMUP_LAG_TAUS` time constants
            of the lag model, at least ``warmup_s``. ``warmup_s`` (0.02 s, one time constant
            of the paper's motors) was a third of the x650's 55 ms: its first rows carried
            up to 70 % of the start error, 0.06 % on the mass after one eight (hover start,
            still air). The rotation rows have their own start (below).
        rotation_lag_settle_taus: the rotation rows start this many lag time constants
            (``command_lag_s``) after the first sample, their filter channels from rest
            then. The lag model starts at the first command, as if the rotors were already
            there; a vehicle taken over in flight spins at other speeds (a belief 30 % wrong
            commands speeds up to 15 % off the hover's), and the difference decays as
            exp(-t / lag). In the rotation rows it is a torque error, on yaw mostly (the
            rotors' reaction torque and the differential drag), which the first window,
            excited by little more than the commands' jitter while hovering, took for
            inertia and k1 error, and one eight did not undo (x650 from hover, seed 4: Iz
            0.54 % off, 0.09 % with the wait). 0: no wait.
        rotation_start_s: the rotation rows start no earlier than this after the first
            sample (the later of the two; their channels from rest then). In its first
            moments the law flies on the unidentified belief, with loop gains made for
            an inertia 30 % wrong: on a small, agile vehicle the commands' jitter, driven by
            the sensors' noise, was the first window's only excitation, and the gyro's noise
            in the regressor reaches the commands through the rate feedback, so that window
            took the correlation for a k1 error (racer5 from take-off, seeds 4, 5, 6, 9: k1
            +4-6 % after the first window, Iz 0.9-1.7 % off after the eight; 0.08-0.31 % when
            the rows start after 0.5 s). One RLS window (``update_period_s``) by default.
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
        k1_error_prior_std: the same for the relative k1 error, where the vehicle file
            does not say how well its k1 is known (a guessed k1; a bench without a torque
            sensor leaves ~5 %); a file's measured ``k1_std_pct`` is used instead (see
            :func:`k1_error_prior_std`). Where k1/k2 is large (the paper's 5 m) yaw torque
            and Iz are told apart only by the gyroscopic and reaction terms, and one eight
            without it traded them (Iz 1.4 % low on a seed); on a real propeller's ratio the
            data decide.
        com_offset_max_m: an identified CoM offset beyond this is rejected as non-physical
            (None: a quarter of the shortest motor arm of the nominal geometry).
        yaw_coefficient_band: an identified k1 outside [k1 / band, k1 * band] is rejected.
    """

    forgetting: float = PAPER_FORGETTING
    mass_forgetting: float | None = MASS_FORGETTING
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
    mass_warmup_s: float | None = None
    rotation_lag_settle_taus: float = 5.0
    rotation_start_s: float = 0.5
    horizontal_mass_rows: bool = True
    identify_com_offset: bool = True
    identify_yaw_coefficient: bool = True
    identify_thrust_mismatch: bool = True
    thrust_error_prior_std: float | None = 0.005
    k1_error_prior_std: float | None = 0.05
    com_offset_max_m: float | None = None
    yaw_coefficient_band: float = 2.0

    def __post_init__(self) -> None:
        for name in ("forgetting", "mass_forgetting"):
            value = getattr(self, name)
            if value is not None and not 0.0 < value <= 1.0:
                raise IdentificationError(f"{name} must be in (0, 1], got {value}")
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
        for name in ("warmup_s", "mass_warmup_s", "rotation_lag_settle_taus", "rotation_start_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise IdentificationError(f"{name} must be finite and >= 0, got {value}")


def mass_forgetting(config: IdentifierConfig) -> float:
    """The mass block's lambda per RLS iteration (``mass_forgetting``, else ``forgetting``)."""
    return config.forgetting if config.mass_forgetting is None else config.mass_forgetting


def k1_error_prior_std(nominal: Vehicle, config: IdentifierConfig) -> float | None:
    """The prior standard deviation of the relative k1 error: the vehicle file's measured
    ``k1_std_pct`` (at least :data:`K1_PRIOR_STD_MIN`), else ``config.k1_error_prior_std``.

    Why the measurement matters: on the paper's yaw ratio (5 m) a bench file's curve errors
    of 0.2-0.4 % are yaw torques that the data put on k1 and Iz together (the two are told
    apart only by the rotors' reaction torque, 3 % of the yaw torque at the eight's yaw
    frequency): with the generic 5 % prior the chain's k1 came out 2-3 % low and Iz with
    it, while the bench had measured k1 (torque over rpm squared, which no force-sensor
    error enters) to 0.02 %."""
    if nominal.k1_std_pct is not None:
        return max(nominal.k1_std_pct / 100.0, K1_PRIOR_STD_MIN)
    return config.k1_error_prior_std

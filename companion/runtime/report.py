"""What a flight measured: the report and its failsafe events."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.control import (
    SATURATION_AXES,
    ControlOutput,
    ParameterEstimate,
    TrajectoryPoint,
)
from companion.evaluation import identification_errors_pct
from companion.flightlog import table_line
from companion.runtime.config import EXIT_OK
from companion.runtime.finite import estimate_is_finite
from companion.runtime.phase import Phase
from companion.state import VehicleState

if TYPE_CHECKING:
    from companion.follow_monitor import FollowMonitor
    from companion.link import LinkStats


def body_json(mass_kg: float, inertia_kg_m2: np.ndarray) -> dict[str, Any]:
    """A body as the report's JSON shape."""
    return {
        "mass_kg": float(mass_kg),
        "inertia_kg_m2": [[float(v) for v in row] for row in np.asarray(inertia_kg_m2)],
    }


@dataclass
class FailsafeEvent:
    """One failsafe or abnormal event of a flight."""

    t_s: float | None
    kind: str
    detail: str
    action: str

    def as_json(self) -> dict[str, Any]:
        """JSON shape."""
        return {"t_s": self.t_s, "kind": self.kind, "detail": self.detail, "action": self.action}


@dataclass
class FlightReport:
    """What a flight measured; :meth:`as_json` is the ``--json`` object."""

    exit_code: int = EXIT_OK
    outcome: str = "not started"
    phase_reached: str = Phase.CONFIGURE.value
    rms_position_error_m: float | None = None
    max_position_error_m: float | None = None
    trajectory_ticks: int = 0
    ticks: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    overruns: int = 0
    missed_ticks: int = 0
    saturation_fraction: float | None = None
    saturation_s: dict[str, float] | None = None
    identified: ParameterEstimate | None = None
    truth: tuple[float, np.ndarray] | None = None
    failsafes: list[FailsafeEvent] = field(default_factory=list)
    link: dict[str, Any] = field(default_factory=dict)
    compute_us_median: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """The one JSON object ``--json`` prints."""
        ident = self.identified
        ident_json = None if ident is None else body_json(ident.mass_kg, ident.inertia_kg_m2)
        truth_json = None if self.truth is None else body_json(*self.truth)
        err = None
        if ident is not None and self.truth is not None and estimate_is_finite(ident):
            err = identification_errors_pct(ident.mass_kg, ident.inertia_kg_m2, *self.truth)
        out: dict[str, Any] = {
            "outcome": self.outcome,
            "exit_code": self.exit_code,
            "phase_reached": self.phase_reached,
            "rms_position_error_m": self.rms_position_error_m,
            "max_position_error_m": self.max_position_error_m,
            "sim_s": self.sim_s,
            "wall_s": self.wall_s,
            "realtime_factor": self.sim_s / self.wall_s if self.wall_s > 0 else None,
            "identified": ident_json,
            "identifier_healthy": None if ident is None else bool(ident.healthy),
            "truth": truth_json,
            "identification_error_pct": err,
            "saturation_fraction": self.saturation_fraction,
            "saturation_s": self.saturation_s,
            "overruns": self.overruns,
            "missed_ticks": self.missed_ticks,
            "ticks": self.ticks,
            "trajectory_ticks": self.trajectory_ticks,
            "compute_us_median": self.compute_us_median,
            "failsafes": [e.as_json() for e in self.failsafes],
            "link": self.link,
        }
        out.update(self.extra)
        return out


class TrackingStats:
    """The trajectory's tracking error and saturation, tick by tick, for the report."""

    def __init__(self) -> None:
        self.errors_m: list[float] = []
        self._saturated: list[bool] = []
        self._saturated_axes = [0] * len(SATURATION_AXES)

    def add(self, state: VehicleState, ref: TrajectoryPoint, out: ControlOutput) -> None:
        """One trajectory tick's state, reference and output."""
        self.errors_m.append(math.dist(state.pos_nwu_m.tolist(), ref.pos_nwu_m.tolist()))
        self._saturated.append(any(np.asarray(out.saturated).tolist()))
        for i, short in enumerate(np.asarray(out.saturated_axes).tolist()):
            self._saturated_axes[i] += short

    def fill(self, report: FlightReport, period_s: float) -> None:
        """RMS and largest error, saturation fraction and time per axis into the report."""
        report.trajectory_ticks = len(self.errors_m)
        if not self.errors_m:
            return
        err = np.asarray(self.errors_m)
        report.rms_position_error_m = float(np.sqrt(np.mean(err**2)))
        report.max_position_error_m = float(err.max())
        report.saturation_fraction = float(np.mean(self._saturated))
        report.saturation_s = {
            axis: n * period_s
            for axis, n in zip(SATURATION_AXES, self._saturated_axes, strict=True)
        }


NO_P_DIAGONAL = [math.nan] * 7
"""The table's P diagonal for a controller without an identifier."""


def table_row_line(
    state: VehicleState,
    ref: TrajectoryPoint,
    out: ControlOutput,
    cmds: list[float],
    thrust_norm: float,
    est: ParameterEstimate,
    phase: str,
    event: str,
) -> str:
    """One tick as a line of the flight log's table (:func:`companion.flightlog.table_line`)."""
    numbers = [
        *ref.pos_nwu_m.tolist(),
        *ref.vel_nwu_m_s.tolist(),
        ref.yaw_rad,
        *state.pos_nwu_m.tolist(),
        *state.vel_nwu_m_s.tolist(),
        *state.euler_rad.tolist(),
        *state.rate_flu_rad_s.tolist(),
        out.thrust_n,
        *np.asarray(out.torque_flu_n_m, dtype=float).tolist(),
        *np.asarray(out.motor_thrust_n, dtype=float).tolist(),
        *cmds,
        thrust_norm,
        *np.asarray(out.attitude_target_nwu_flu, dtype=float).tolist(),
    ]
    inertia = np.asarray(est.inertia_kg_m2, dtype=float).tolist()
    (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = inertia
    p_diag = NO_P_DIAGONAL if est.covariance is None else np.diag(est.covariance).tolist()
    return table_line(
        state.t_s,
        phase,
        numbers,
        np.asarray(out.saturated).tolist(),
        [est.mass_kg, ixx, ixy, ixz, iyy, iyz, izz, *p_diag],
        est.healthy,
        event,
    )


def link_counters(
    stats: LinkStats, implausible_states: int, follow: FollowMonitor, signing: Any
) -> dict[str, Any]:
    """The report's ``link`` object: the link's counters, the telemetry gate's rejections,
    the setpoint echoes judged, and (``signing`` not None) the signing counters."""
    out: dict[str, Any] = {
        "received": stats.received,
        "sent": stats.sent,
        "bad_packets": stats.bad_packets,
        "foreign": stats.foreign,
        "foreign_address": stats.foreign_address,
        "implausible_states": implausible_states,
        "echoes_judged": follow.reports,
        "echoes_exact": follow.exact,
        "echoes_foreign": follow.foreign,
        "command_resends": stats.command_resends,
        "repeats": stats.repeats,
        "statustext": stats.statustexts[-20:],
    }
    if signing is not None:
        out["signing"] = signing.counters.as_dict()
    return out

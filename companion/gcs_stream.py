"""The on-line identification as a ground station sees it: NAMED_VALUE_FLOAT and STATUSTEXT.

Pure: an estimate, its relative standard deviations and the identifier's health in; the
(name, value) pairs of the NAMED_VALUE_FLOAT messages and the STATUSTEXT texts out. The
runtime sends them (a few times a second of vehicle time) and ``sitl serve`` forwards them to
its other endpoints, so MAVProxy on 14550 can graph them::

    graph NAMED_VALUE_FLOAT[id_mass].value
    graph NAMED_VALUE_FLOAT[id_sd_M].value NAMED_VALUE_FLOAT[id_sd_Ix].value

Names are at most 10 characters (the message's field). Relative standard deviations are
fractions (0.01 = 1 %); the identifier reports infinity before it has data, sent as -1 so a
plot stays readable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

NAME_MAX_CHARS = 10
"""NAMED_VALUE_FLOAT.name is char[10]."""
STATUSTEXT_MAX_CHARS = 50
"""STATUSTEXT.text is char[50]."""
STREAM_PERIOD_S = 0.2
"""One report per 0.2 s of vehicle time: 5 Hz, a ground station's plotting rate."""
CONVERGED_RELATIVE_STD = 0.02
"""The estimate is reported converged once the mass's and the principal moments' relative
standard deviations are all below this (the adaptive law's adoption threshold)."""
REJECTED_TEXT_EVERY_S = 5.0
"""Rejected iterations are said at most this often (vehicle time): a poorly excited phase can
reject one every window, and a ground station's message list is no log."""
NO_STD = -1.0
"""Sent for a standard deviation not known yet (infinite)."""

# Phi order (Ix, Ixy, Ixz, Iy, Iyz, Iz, M): the relative-std entries by name.
STD_NAMES = (
    ("id_sd_Ix", 0),
    ("id_sd_Iy", 3),
    ("id_sd_Iz", 5),
    ("id_sd_Ixy", 1),
    ("id_sd_Ixz", 2),
    ("id_sd_Iyz", 4),
    ("id_sd_M", 6),
)
PRINCIPAL_AND_MASS = (0, 3, 5, 6)
NAMES = (
    "id_mass",
    "id_Ixx",
    "id_Iyy",
    "id_Izz",
    "id_Ixy",
    "id_Ixz",
    "id_Iyz",
    *(name for name, _ in STD_NAMES),
    "id_health",
    "id_iter",
    "id_reject",
)
"""Every name sent, in order: estimate (kg, kg m^2), relative std, health (1 healthy, 0
frozen), RLS iterations, rejected iterations."""


@dataclass(frozen=True)
class IdentifierReport:
    """One look at the identifier: what the ground station is sent.

    ``relative_std`` is in Phi order (Ix, Ixy, Ixz, Iy, Iyz, Iz, M), fractions, inf unknown."""

    mass_kg: float
    inertia_kg_m2: np.ndarray
    relative_std: Sequence[float]
    healthy: bool
    iterations: int
    rejected: int
    reason: str = ""


def identifier_report(identifier: Any) -> IdentifierReport:
    """The :class:`IdentifierReport` of an identifier now (its estimate, the relative standard
    deviations, health and counters)."""
    est = identifier.estimate()
    return IdentifierReport(
        mass_kg=est.mass_kg,
        inertia_kg_m2=est.inertia_kg_m2,
        relative_std=identifier.relative_std().tolist(),
        healthy=bool(identifier.healthy),
        iterations=int(identifier.iterations),
        rejected=int(identifier.rejected),
        reason=str(identifier.reason),
    )


def named_values(report: IdentifierReport) -> list[tuple[str, float]]:
    """The (name, value) pairs of one report's NAMED_VALUE_FLOAT messages, in :data:`NAMES`
    order."""
    inertia = np.asarray(report.inertia_kg_m2, dtype=float)
    values = [
        report.mass_kg,
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    values += [_std(report.relative_std[k]) for _, k in STD_NAMES]
    values += [1.0 if report.healthy else 0.0, float(report.iterations), float(report.rejected)]
    return [(name, float(v)) for name, v in zip(NAMES, values, strict=True)]


def _std(value: float) -> float:
    return float(value) if math.isfinite(value) else NO_STD


def converged(relative_std: Sequence[float]) -> bool:
    """Mass and principal moments all known to :data:`CONVERGED_RELATIVE_STD`."""
    return all(relative_std[k] < CONVERGED_RELATIVE_STD for k in PRINCIPAL_AND_MASS)


class EventWatch:
    """The STATUSTEXT texts a sequence of reports calls for: the estimate converged, an
    iteration was rejected by a guard, the identifier froze itself. Each is said once;
    rejections again when more follow, at most every :data:`REJECTED_TEXT_EVERY_S`."""

    def __init__(self) -> None:
        self._converged = False
        self._rejected = 0
        self._rejected_said_s = -math.inf
        self._frozen = False

    def texts(self, report: IdentifierReport, t_s: float) -> list[str]:
        """The texts ``report`` at vehicle time ``t_s`` adds (0 to 3), each at most 50
        characters."""
        out = []
        if not self._converged and report.healthy and converged(report.relative_std):
            self._converged = True
            sd = max(report.relative_std[k] for k in PRINCIPAL_AND_MASS)
            out.append(f"id converged: mass {report.mass_kg:.3f} kg, sd {sd:.1%}")
        if (
            report.rejected > self._rejected
            and t_s >= self._rejected_said_s + REJECTED_TEXT_EVERY_S
        ):
            self._rejected = report.rejected
            self._rejected_said_s = t_s
            out.append(f"id rejected an update ({report.rejected} so far)")
        if not report.healthy and not self._frozen:
            self._frozen = True
            out.append(f"id frozen: {report.reason or 'guard'}")
        return [text[:STATUSTEXT_MAX_CHARS] for text in out]


class StreamSchedule:
    """Due every :data:`STREAM_PERIOD_S` of vehicle time (the time is an input)."""

    def __init__(self, period_s: float = STREAM_PERIOD_S) -> None:
        self.period_s = period_s
        self._next_s = -math.inf

    def due(self, t_s: float) -> bool:
        """True (and the next report scheduled) when a report is due at ``t_s``."""
        if t_s < self._next_s:
            return False
        # the next slot on the grid, or a period from now after a pause in the telemetry
        grid = self._next_s + self.period_s
        self._next_s = grid if grid > t_s else t_s + self.period_s
        return True

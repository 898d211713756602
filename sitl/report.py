"""The paper's evidence regenerated: figures 5-11 and a table that checks each claim.

The statistics are pure functions of sweep rows and recorded flights; :func:`build_report`
is the shell that flies the few reference flights the figures need and writes PNGs and a
Markdown table.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.controllers import CONTROLLER_NAMES
from companion.plotting import log_limits, positive_or_nan
from companion.progress import Progress
from sitl.errors import ReportError
from sitl.harness import P_OFFDIAG_ENTRIES, FlightConfig, FlightResult, run_flight

MASS_PRINCIPAL_LIMIT_PCT = 1.0
"""Paper, section 5: mass and principal moments identified within 1 %."""
TENSOR_NORM_LIMIT_PCT = 5.0
"""Paper, section 5: inertia tensor norm within 5 %."""
EFFECTIVE_RATIO_LIMIT = 1.25
"""'Works effectively': adaptive RMS error within 1.25x the error with perfect parameters."""
EFFECTIVE_RANGE = (-0.4, 0.8)
EARLY_WINDOW_S = 5.0
"""'Early in adaptation': the first seconds of a flight from badly wrong parameters."""
AGGRESSIVE_PERIOD_FACTOR = 0.6
"""The aggressive manoeuvre flies the eight in this fraction of its nominal period."""
EARLY_ERRORS = (-0.4, 0.8)
TENSOR_NORM_ERROR = "inertia tensor norm error norm(I_est - I) / norm(I)"
"""The quantity the tensor-norm claim checks (companion.evaluation's ``tensor_norm``, Frobenius
norms): claims.md and Fig. 7 call it by this one name."""
NORM_DIFFERENCE = "norm difference abs(norm(I_est) - norm(I)) / norm(I)"
"""The paper's 'modulus of the inertia tensor' error: weaker (a wrong tensor of the right size
scores zero), drawn in Fig. 7 beside the claimed quantity and never called by its name."""


@dataclass(frozen=True)
class CurvePoint:
    """RMS position error statistics over seeds at one parameter error."""

    error: float
    mean_rms_m: float
    std_rms_m: float
    seeds: int
    values_m: tuple[float, ...] = ()
    """Each seed's RMS error."""


def error_curves(
    rows: Iterable[dict[str, Any]], target: str = "all", turbulence: str | None = None
) -> dict[tuple[str, bool], list[CurvePoint]]:
    """RMS position error vs parameter error, per (controller, adaptive), averaged over seeds."""
    groups: dict[tuple[str, bool, float], list[float]] = defaultdict(list)
    for row in rows:
        cfg = row["config"]
        if cfg.get("param_error_target", "all") != target:
            continue
        if turbulence is not None and cfg.get("turbulence") != turbulence:
            continue
        rms = float(row["summary"]["rms_position_error_m"])
        key = (cfg["controller"], bool(cfg["adaptive"]), round(float(cfg["param_error"]), 6))
        groups[key].append(rms)
    curves: dict[tuple[str, bool], list[CurvePoint]] = defaultdict(list)
    for (controller, adaptive, error), values in sorted(groups.items()):
        arr = np.array(values)
        curves[(controller, adaptive)].append(
            CurvePoint(error, float(arr.mean()), float(arr.std()), len(values), tuple(values))
        )
    return dict(curves)


def effectiveness_ratio(curve: Sequence[CurvePoint], lo: float, hi: float) -> float | None:
    """Worst ratio of RMS error to the perfect-parameter RMS error over ``lo..hi``."""
    base = [p for p in curve if abs(p.error) < 1e-9]
    inside = [p for p in curve if lo - 1e-9 <= p.error <= hi + 1e-9]
    if not base or not inside or base[0].mean_rms_m <= 0:
        return None
    return max(p.mean_rms_m for p in inside) / base[0].mean_rms_m


def rms_over_window(t_s: np.ndarray, error_m: np.ndarray, start_s: float, stop_s: float) -> float:
    """RMS of a position error norm series over ``start_s <= t < stop_s``."""
    mask = (t_s >= start_s) & (t_s < stop_s)
    if not np.any(mask):
        raise ReportError(f"no samples between {start_s} s and {stop_s} s")
    return float(np.sqrt(np.mean(error_m[mask] ** 2)))


def position_error_norm(series: dict[str, np.ndarray]) -> np.ndarray:
    """|pos - ref| at each recorded sample, m."""
    return np.linalg.norm(series["pos_nwu_m"] - series["ref_pos_nwu_m"], axis=1)


def inertia_from_phi(phi: np.ndarray) -> np.ndarray:
    """N x 3 x 3 inertia tensors from N x 7 Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M) rows."""
    ix, ixy, ixz, iy, iyz, iz = (phi[:, i] for i in range(6))
    return np.stack(
        [
            np.stack([ix, ixy, ixz], axis=1),
            np.stack([ixy, iy, iyz], axis=1),
            np.stack([ixz, iyz, iz], axis=1),
        ],
        axis=1,
    )


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, what was measured for it and whether it holds."""

    claim: str
    measured: str
    criterion: str
    passed: bool | None


def claims_table(claims: Sequence[Claim]) -> str:
    """The claims as a Markdown table."""
    lines = ["| claim of the paper | measured | criterion | result |", "|---|---|---|---|"]
    for c in claims:
        verdict = "n/a" if c.passed is None else ("pass" if c.passed else "FAIL")
        lines.append(f"| {c.claim} | {c.measured} | {c.criterion} | {verdict} |")
    return "\n".join(lines) + "\n"


def _pct(x: float) -> str:
    return f"{x:.2f} %"


def evaluate_claims(
    rows: Sequence[dict[str, Any]],
    reference: dict[str, Any],
    early_rms: dict[tuple[str, float], float],
    aggressive_rms: dict[str, float],
) -> list[Claim]:
    """Check each claim of the paper against a sweep, the reference flight's summary, the
    early-adaptation RMS per (controller, error) and the aggressive-manoeuvre RMS per controller.
    """
    ident = reference["identification_error_pct"]
    mass_principal = max(abs(ident["mass"]), abs(ident["principal_max"]))
    claims = [
        Claim(
            "mass and principal moments of inertia identified within 1 %",
            f"mass {_pct(abs(ident['mass']))}, principal max {_pct(abs(ident['principal_max']))}",
            "< 1 %",
            mass_principal < MASS_PRINCIPAL_LIMIT_PCT,
        ),
        Claim(
            f"{TENSOR_NORM_ERROR} within 5 %",
            _pct(abs(ident["tensor_norm"])),
            "< 5 %",
            abs(ident["tensor_norm"]) < TENSOR_NORM_LIMIT_PCT,
        ),
    ]
    curves = error_curves(rows)
    lo, hi = EFFECTIVE_RANGE
    for controller in CONTROLLER_NAMES:
        adaptive = curves.get((controller, True))
        fixed = curves.get((controller, False))
        ratio = effectiveness_ratio(adaptive, lo, hi) if adaptive else None
        fixed_ratio = effectiveness_ratio(fixed, lo, hi) if fixed else None
        covered = (
            bool(adaptive)
            and min(p.error for p in adaptive) <= lo + 1e-9
            and max(p.error for p in adaptive) >= hi - 1e-9
        )
        measured = "not in the sweep" if ratio is None else f"worst {ratio:.2f}x"
        if fixed_ratio is not None:
            measured += f" (non-adaptive {fixed_ratio:.2f}x)"
        claims.append(
            Claim(
                f"adaptive {controller} effective for parameter errors -40 % .. +80 %",
                measured,
                f"RMS <= {EFFECTIVE_RATIO_LIMIT}x perfect-parameter RMS over the whole range",
                None if ratio is None or not covered else ratio <= EFFECTIVE_RATIO_LIMIT,
            )
        )
    if {"inverse-dynamics", "state-feedback"} <= aggressive_rms.keys():
        inv, sfb = aggressive_rms["inverse-dynamics"], aggressive_rms["state-feedback"]
        claims.append(
            Claim(
                "inverse dynamics performs best for aggressive manoeuvres",
                f"RMS inverse dynamics {inv * 100:.1f} cm, state feedback {sfb * 100:.1f} cm",
                "inverse dynamics < state feedback",
                inv < sfb,
            )
        )
    for error in EARLY_ERRORS:
        inv = early_rms.get(("inverse-dynamics", error))
        sfb = early_rms.get(("state-feedback", error))
        if inv is None or sfb is None:
            continue
        claims.append(
            Claim(
                f"state feedback performs best early in adaptation (start {error:+.0%} wrong)",
                f"RMS first {EARLY_WINDOW_S:g} s: state feedback {sfb * 100:.1f} cm, "
                f"inverse dynamics {inv * 100:.1f} cm",
                "state feedback < inverse dynamics",
                sfb < inv,
            )
        )
    return claims


def _fly(config: FlightConfig) -> FlightResult:
    return run_flight(config)


class _InProcess:
    """The executor interface's ``map`` in this process (one worker: no pool to start)."""

    def map(self, fn, items):
        return map(fn, items)

    def __enter__(self) -> _InProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


def reference_configs(base: FlightConfig, reference_error: float) -> dict[str, FlightConfig]:
    """The recorded flights a report needs, by name."""
    configs = {
        "reference": replace(
            base,
            controller="inverse-dynamics",
            adaptive=True,
            param_error=reference_error,
            param_error_target="all",
            record=True,
        )
    }
    for controller in CONTROLLER_NAMES:
        for error in EARLY_ERRORS:
            configs[f"early/{controller}/{error:+.2f}"] = replace(
                base,
                controller=controller,
                adaptive=True,
                param_error=error,
                param_error_target="all",
                record=True,
            )
        configs[f"aggressive/{controller}"] = replace(
            base,
            controller=controller,
            adaptive=True,
            param_error=0.0,
            period_s=base.period_s * AGGRESSIVE_PERIOD_FACTOR,
            record=True,
        )
    return configs


def tensor_norm_error(inertia_est: np.ndarray, inertia_true: np.ndarray) -> np.ndarray:
    """:data:`TENSOR_NORM_ERROR` of N x 3 x 3 estimates against the true 3 x 3 tensor (N,)."""
    return np.linalg.norm(inertia_est - inertia_true, axis=(1, 2)) / np.linalg.norm(inertia_true)


def _plot_error_curves(plt, curves, controller: str, title: str, path: Path) -> None:
    """RMS error vs initial parameter error on a log axis: each seed as a dot, the mean as a
    line, the seeds' spread as a bar from the smallest to the largest."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    arrays = []
    for adaptive, style, color in ((True, "o-", "C0"), (False, "s--", "C1")):
        pts = curves.get((controller, adaptive), [])
        if not pts:
            continue
        x = np.array([100 * p.error for p in pts])
        mean = np.array([100 * p.mean_rms_m for p in pts])
        lo = np.array([100 * min(p.values_m) for p in pts])
        hi = np.array([100 * max(p.values_m) for p in pts])
        arrays += [lo, hi]
        seeds = max(p.seeds for p in pts)
        ax.errorbar(
            x, mean, yerr=[mean - lo, hi - mean], fmt=style, color=color, capsize=3, ms=4,
            label=f"{'adaptive' if adaptive else 'non-adaptive'}: mean, min..max of {seeds} seeds",
        )  # fmt: skip
        for p, xi in zip(pts, x, strict=True):
            ax.plot([xi] * len(p.values_m), 100 * np.array(p.values_m), ".", color=color, ms=3)
    ax.set_yscale("log")
    limits = log_limits(arrays)
    if limits is not None:
        ax.set_ylim(*limits)
    ax.set_xlabel("initial error of mass and inertia, %")
    ax.set_ylabel("RMS position error (path), cm")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _save_log_plot(
    plt,
    path: Path,
    t_s: np.ndarray,
    lines: list[tuple[np.ndarray, str | None, str]],
    ylabel: str,
    title: str,
    limit: tuple[float, str] | None = None,
) -> None:
    """Series (values, label, line style) against time on a log y axis whose range the data
    set (zeros are gaps, not 1e-300); ``limit`` a horizontal (value, label) line. PNG."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for values, label, style in lines:
        ax.semilogy(t_s, positive_or_nan(values), style, label=label, lw=1.2)
    arrays = [v for v, _, _ in lines]
    if limit is not None:
        ax.axhline(limit[0], color="k", lw=0.8, ls=":", label=limit[1])
        arrays.append(np.array([limit[0]]))
    limits = log_limits(arrays)
    if limits is not None:
        ax.set_ylim(*limits)
    ax.set_xlabel("vehicle time, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if any(label for _, label, _ in lines) or limit is not None:
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_figures(
    out_dir: Path, rows: Sequence[dict[str, Any]], reference: FlightResult
) -> list[Path]:
    """PNG figures matching the paper's Figs. 5-11; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = reference.series
    if series is None:
        raise ReportError("the reference flight was not recorded")
    truth = reference.summary["truth"]
    inertia_true = np.array(truth["inertia_kg_m2"])
    t = series["t_s"]
    written = []

    ref, pos = series["ref_pos_nwu_m"], series["pos_nwu_m"]
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(11, 4.4), width_ratios=(1.3, 1))
    # the reference as a wide light band under the flown line, so both stay visible
    ax.plot(ref[:, 0], ref[:, 1], color="0.75", lw=5, solid_capstyle="round", label="reference")
    ax.plot(pos[:, 0], pos[:, 1], "C0", lw=1, label="flown")
    ax.plot(pos[0, 0], pos[0, 1], "o", color="C3", ms=5, label="start")
    ax.set_xlabel("x north, m")
    ax.set_ylabel("y west, m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fig. 5: the figure-eight, seen from above", fontsize=10)
    ax.legend(fontsize=8)
    ax_err.semilogy(t, positive_or_nan(1000 * position_error_norm(series)), "C3", lw=1)
    ax_err.set_xlabel("vehicle time, s")
    ax_err.set_ylabel("position error |p - p_ref|, mm")
    ax_err.set_title(
        f"adaptive inverse dynamics from {reference.summary['config']['param_error']:+.0%} wrong",
        fontsize=10,
    )
    ax_err.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    written.append(out_dir / "fig05_trajectory.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    inertia_est = inertia_from_phi(series["phi"])
    norm_true = np.linalg.norm(inertia_true)
    iz_err = np.abs(inertia_est[:, 2, 2] - inertia_true[2, 2]) / inertia_true[2, 2]
    tensor_err = tensor_norm_error(inertia_est, inertia_true)
    norm_diff = np.abs(np.linalg.norm(inertia_est, axis=(1, 2)) - norm_true) / norm_true
    written.append(out_dir / "fig06_iz_error.png")
    _save_log_plot(
        plt, written[-1], t, [(100 * iz_err, "|Iz_est - Iz| / Iz", "C0-")],
        "relative error, %", "Fig. 6: identification error of Iz",
        (MASS_PRINCIPAL_LIMIT_PCT, "claim: principal moments within 1 %"),
    )  # fmt: skip
    written.append(out_dir / "fig07_tensor_norm_error.png")
    _save_log_plot(
        plt, written[-1], t,
        [(100 * tensor_err, TENSOR_NORM_ERROR, "C0-"), (100 * norm_diff, NORM_DIFFERENCE, "C1--")],
        "relative error, %", f"Fig. 7: {TENSOR_NORM_ERROR}",
        (TENSOR_NORM_LIMIT_PCT, "claim: tensor norm error within 5 %"),
    )  # fmt: skip

    curves = error_curves(rows)
    for name, controller, title in (
        ("fig08_inverse_dynamics.png", "inverse-dynamics", "Fig. 8: inverse dynamics"),
        ("fig09_state_feedback.png", "state-feedback", "Fig. 9: full state feedback"),
    ):
        written.append(out_dir / name)
        _plot_error_curves(plt, curves, controller, title, written[-1])

    labels = ("Ix", "Ixy", "Ixz", "Iy", "Iyz", "Iz", "M")
    styles = ("-", "--", "-.", ":")
    p_diag = series["P_diag"]
    written.append(out_dir / "fig10_p_diag.png")
    diag_lines = [
        (np.abs(p_diag[:, i]), f"P[{name}]", f"C{i}{styles[i % 4]}")
        for i, name in enumerate(labels)
    ]
    _save_log_plot(plt, written[-1], t, diag_lines, "|P_ii|", "Fig. 10: diagonal of P")
    p_off = series["P_offdiag"]
    off_lines = [
        (np.abs(p_off[:, j]), f"P[{labels[row]},{labels[col]}]", f"C{j}{styles[j % 4]}")
        for j, (row, col) in enumerate(P_OFFDIAG_ENTRIES)
    ]
    written.append(out_dir / "fig11_p_offdiag.png")
    _save_log_plot(
        plt, written[-1], t, off_lines, "|P_ij|",
        "Fig. 11: off-diagonal entries of P (0 before the first update: not drawn)",
    )  # fmt: skip
    return written


def base_config_from_rows(rows: Sequence[dict[str, Any]]) -> FlightConfig:
    """The flight settings a sweep shared (vehicle files, duration, path), as a config."""
    if not rows:
        raise ReportError("the sweep has no rows")
    cfg = rows[0]["config"]
    fields = FlightConfig.__dataclass_fields__
    shared = {
        k: v
        for k, v in cfg.items()
        if k in fields
        and k not in ("controller", "adaptive", "param_error", "param_error_target", "seed")
    }
    return replace(FlightConfig(), **shared)


def build_report(
    rows: Sequence[dict[str, Any]],
    out_dir: Path,
    reference_error: float = 0.3,
    workers: int = 1,
    plots: bool = True,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Fly the reference flights, write the figures and ``claims.md``; return what was made.

    ``progress`` counts the reference flights and then the figures. Without matplotlib the
    figures are skipped and the result's ``figures_skipped`` says why."""
    out_dir.mkdir(parents=True, exist_ok=True)
    base = base_config_from_rows(rows)
    configs = reference_configs(base, reference_error)
    names = list(configs)
    if progress is not None:
        progress.total = len(names) + (1 if plots else 0)
    flights = [configs[n] for n in names]
    results: dict[str, FlightResult] = {}
    with ProcessPoolExecutor(max_workers=workers) if workers > 1 else _InProcess() as pool:
        for name, result in zip(names, pool.map(_fly, flights), strict=True):
            results[name] = result
            if progress is not None:
                progress.advance(text=f"flew {name}")
    early = {}
    for controller in CONTROLLER_NAMES:
        for error in EARLY_ERRORS:
            s = results[f"early/{controller}/{error:+.2f}"].series
            early[(controller, error)] = rms_over_window(
                s["t_s"], position_error_norm(s), 0.0, EARLY_WINDOW_S
            )
    aggressive = {
        c: results[f"aggressive/{c}"].summary["rms_position_error_m"] for c in CONTROLLER_NAMES
    }
    reference = results["reference"]
    claims = evaluate_claims(rows, reference.summary, early, aggressive)
    table = claims_table(claims)
    (out_dir / "claims.md").write_text(
        "# The paper's claims, checked\n\n"
        f"Sweep of {len(rows)} flights, {base.start} start (docs/sitl.md); reference flight: "
        f"adaptive inverse dynamics from {reference_error:+.0%} wrong parameters.\n\n" + table,
        encoding="utf-8",
    )
    figures: list[Path] = []
    skipped = None
    if plots:
        try:
            figures = write_figures(out_dir, rows, reference)
        except ImportError as exc:
            skipped = f"matplotlib is not installed ({exc}); pip install 'asymquad[plots]'"
        if progress is not None:
            progress.advance(text="figures")
    return {
        "claims": [asdict(c) for c in claims],
        "table": str(out_dir / "claims.md"),
        "figures": [str(p) for p in figures],
        "figures_skipped": skipped,
        "passed": all(c.passed for c in claims if c.passed is not None),
        "reference": reference.summary,
    }

"""Sweep-log rows to what :mod:`bench.fit` fits: per motor step means (each branch
referenced to its own tare) and the sensors' creep measured on the runs that have a dwell.
Pure: rows (mappings of the sweep log's columns, see :mod:`bench.sweep`) in, numbers out.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import replace

import numpy as np

from bench.creep import CreepFit, creep_n, fit_creep
from bench.fit import MIN_THRUST_N, StepMean


def dwelt_runs(rows: list[Mapping[str, str]]) -> list[tuple[int, list[int], np.ndarray]]:
    """(motor, row indices, phases) of every run of a motor that has a dwell and a tare
    (the runs :func:`measure_creep` measures and :func:`bench.outputs.remove_creep`
    corrects)."""
    runs: dict[tuple[int, int], list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        runs[(int(r["motor"]), int(r["run"]))].append(i)
    out = []
    for (motor, _), index in sorted(runs.items()):
        phases = np.array([rows[i]["phase"] for i in index])
        if (phases == "dwell").any() and (phases == "tare_open").any():
            out.append((motor, index, phases))
    return out


def run_forces(
    rows: list[Mapping[str, str]], index: list[int], phases: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Board times (s) of a run's rows and their force over its opening tare (N)."""
    t_s = np.array([float(rows[i]["board_time_ms"]) for i in index]) / 1000.0
    force = np.array([float(rows[i]["force_n"]) for i in index])
    return t_s, force - float(force[phases == "tare_open"].mean())


def measure_creep(rows: Iterable[Mapping[str, str]]) -> dict[int, CreepFit]:
    """The sensors' creep per motor, from every run of a motor that has a dwell
    (:mod:`bench.creep`; the low pass starts at the run's opening tare), with the share of
    its step means that was creep."""
    rows = list(rows)
    dwelt = dwelt_runs(rows)
    if not dwelt:
        return {}
    forces = [run_forces(rows, index, phases) for _, index, phases in dwelt]
    dwells = [phases == "dwell" for _, _, phases in dwelt]
    fits = fit_creep([(t, f, d) for (t, f), d in zip(forces, dwells, strict=True)])
    out = {}
    for (motor, _, phases), (t_s, force), fit in zip(dwelt, forces, fits, strict=True):
        avg = phases == "avg"
        carried = creep_n(t_s, force, fit)[avg].sum() / max(force[avg].sum(), MIN_THRUST_N)
        out[motor] = replace(fit, step_share=float(carried))
    return out


def step_means(rows: Iterable[Mapping[str, str]]) -> dict[int, list[StepMean]]:
    """Per motor step means from sweep-log rows (see :mod:`bench.sweep`).

    Rising steps are referenced to the opening tare of their run and falling steps to the
    closing tare (the opening one if the run was cut before it).
    """
    force: dict[tuple, list[float]] = defaultdict(list)
    extra: dict[tuple, list[tuple[float, float, float]]] = defaultdict(list)
    tares: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        motor, run, phase = int(r["motor"]), int(r["run"]), r["phase"]
        f = float(r["force_n"])
        if phase in ("tare_open", "tare_close"):
            tares[(motor, run, phase)].append(f)
        elif phase == "avg":
            key = (motor, run, int(r["step"]), r["direction"], int(r["pwm_us"]))
            force[key].append(f)
            extra[key].append(
                tuple(
                    float(r[c]) if r.get(c) not in (None, "") else np.nan
                    for c in ("rpm", "torque_n_m", "current_a")
                )
            )
    out: dict[int, list[StepMean]] = defaultdict(list)
    for key, values in sorted(force.items()):
        motor, run, _, direction, pwm = key
        opening = tares.get((motor, run, "tare_open"))
        closing = tares.get((motor, run, "tare_close"))
        if not opening:
            continue
        tare = np.mean(closing if direction == "down" and closing else opening)
        vals = np.array(values)
        ex = np.array(extra[key])
        means = [
            float(np.nanmean(ex[:, i])) if np.isfinite(ex[:, i]).any() else None for i in range(3)
        ]
        out[motor].append(
            StepMean(
                pwm_us=float(pwm),
                direction=-1 if direction == "up" else 1,
                thrust_n=float(vals.mean() - tare),
                thrust_se_n=float(vals.std(ddof=1) / np.sqrt(vals.size)) if vals.size > 1 else 0.0,
                n=int(vals.size),
                rpm=means[0],
                torque_n_m=means[1],
                current_a=means[2],
            )
        )
    return dict(out)

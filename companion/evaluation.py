"""How well an estimate of the rigid body matches the truth (for reports, not for flight)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

PERCENT = 100.0


def identification_errors_pct(
    mass_kg: float, inertia_kg_m2: np.ndarray, truth_mass_kg: float, truth_inertia_kg_m2: np.ndarray
) -> dict[str, float]:
    """Relative errors of an estimate against the truth, in percent (the JSON's
    ``identification_error_pct``, as the consoles print them).

    mass: |dM| / M. principal_max: max over the diagonal of |dI_ii| / I_ii. product_max:
    max over the off-diagonal of |dI_ij| / |I_ij| (entries that are zero in the truth are
    skipped). tensor_norm: ||dI||_F / ||I||_F. norm_difference: | ||I_est|| - ||I|| | / ||I||
    (the paper's "modulus of the inertia tensor"; weaker than tensor_norm).
    """
    est = np.asarray(inertia_kg_m2, dtype=float)
    true = np.asarray(truth_inertia_kg_m2, dtype=float)
    diff = est - true
    off = [(0, 1), (0, 2), (1, 2)]
    products = [abs(diff[i, j]) / abs(true[i, j]) for i, j in off if true[i, j] != 0.0]
    norm = float(np.linalg.norm(true))
    fractions = {
        "mass": abs(mass_kg - truth_mass_kg) / truth_mass_kg,
        "principal_max": float(max(abs(diff[k, k]) / true[k, k] for k in range(3))),
        "product_max": float(max(products)) if products else 0.0,
        "tensor_norm": float(np.linalg.norm(diff)) / norm,
        "norm_difference": abs(float(np.linalg.norm(est)) - norm) / norm,
    }
    return {key: PERCENT * value for key, value in fractions.items()}


def saturation_line(saturation_s: Mapping[str, float]) -> str:
    """The console line of a flight's per-axis saturation times (``saturation_s``)."""
    return "axes not delivered: " + ", ".join(
        f"{axis} {seconds:.2f} s" for axis, seconds in saturation_s.items()
    )

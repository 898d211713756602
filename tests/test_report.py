from dataclasses import replace

import numpy as np
import pytest

from sitl.harness import FlightConfig
from sitl.report import (
    build_report,
    effectiveness_ratio,
    error_curves,
    evaluate_claims,
    inertia_from_phi,
    rms_over_window,
)
from sitl.sweep import SweepSpec, read_results, run_sweep


def _row(controller, adaptive, error, rms, seed=0):
    return {
        "key": f"{controller}{adaptive}{error}{seed}",
        "config": {
            "controller": controller,
            "adaptive": adaptive,
            "param_error": error,
            "param_error_target": "all",
            "turbulence": "none",
            "seed": seed,
        },
        "summary": {"rms_position_error_m": rms},
    }


def test_error_curves_average_over_seeds_and_ratio_uses_perfect_parameters():
    rows = [
        _row("inverse-dynamics", True, e, 0.1 + abs(e) * 0.1, s)
        for e in (-0.4, 0.0, 0.8)
        for s in (0, 1)
    ]
    rows.append(_row("inverse-dynamics", True, 0.0, 0.14, 2))
    curves = error_curves(rows)
    zero = next(p for p in curves[("inverse-dynamics", True)] if p.error == 0.0)
    assert zero.seeds == 3
    assert zero.mean_rms_m == pytest.approx((0.1 + 0.1 + 0.14) / 3)
    ratio = effectiveness_ratio(curves[("inverse-dynamics", True)], -0.4, 0.8)
    assert ratio == pytest.approx(0.18 / zero.mean_rms_m)


def test_claims_fail_when_numbers_miss_and_pass_when_they_meet():
    rows = [
        _row(c, a, e, 0.10 if a else 0.10 + abs(e))
        for c in ("inverse-dynamics", "state-feedback")
        for a in (True, False)
        for e in (-0.4, 0.0, 0.8)
    ]
    good = {
        "identification_error_pct": {
            "mass": 0.1,
            "principal_max": 0.4,
            "product_max": 20.0,
            "tensor_norm": 1.0,
        }
    }
    bad = {
        "identification_error_pct": {
            "mass": 2.0,
            "principal_max": 0.4,
            "product_max": 20.0,
            "tensor_norm": 9.0,
        }
    }
    early = {("inverse-dynamics", -0.4): 0.3, ("state-feedback", -0.4): 0.2}
    aggressive = {"inverse-dynamics": 0.05, "state-feedback": 0.08}
    verdicts = [c.passed for c in evaluate_claims(rows, good, early, aggressive)]
    assert verdicts == [True, True, True, True, True, True]
    verdicts = [c.passed for c in evaluate_claims(rows, bad, early, aggressive)]
    assert verdicts[:2] == [False, False]


def test_inertia_from_phi_builds_symmetric_tensors():
    phi = np.array([[1.0, -0.1, -0.2, 2.0, -0.3, 3.0, 0.7]])
    tensor = inertia_from_phi(phi)[0]
    assert np.allclose(tensor, tensor.T)
    assert np.allclose(np.diag(tensor), [1.0, 2.0, 3.0])
    assert tensor[1, 2] == -0.3


def test_rms_over_window_uses_only_the_window():
    t = np.arange(10.0)
    e = np.where(t < 5, 2.0, 0.0)
    assert rms_over_window(t, e, 0.0, 5.0) == 2.0
    assert rms_over_window(t, e, 5.0, 10.0) == 0.0


def test_report_builds_figures_and_claims_from_a_small_sweep(tmp_path):
    base = replace(FlightConfig(), duration_s=6.0)
    spec = SweepSpec(errors=(-0.4, 0.0, 0.8), seeds=(0,), base=base)
    run_sweep(spec, tmp_path / "sweep.jsonl", workers=2)
    report = build_report(read_results(tmp_path / "sweep.jsonl"), tmp_path / "report", workers=2)
    names = sorted(p.split("/")[-1] for p in report["figures"])
    assert names == [
        "fig05_trajectory.png",
        "fig06_iz_error.png",
        "fig07_tensor_norm_error.png",
        "fig08_inverse_dynamics.png",
        "fig09_state_feedback.png",
        "fig10_p_diag.png",
        "fig11_p_offdiag.png",
    ]
    for f in report["figures"]:
        assert (tmp_path / "report" / f.split("/")[-1]).stat().st_size > 5000
    table = (tmp_path / "report" / "claims.md").read_text()
    assert "tensor norm" in table
    assert table.count("| pass |") + table.count("| FAIL |") >= 5

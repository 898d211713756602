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


def test_fig7_and_the_claims_table_name_and_compute_one_quantity():
    from companion.evaluation import identification_errors_pct
    from sitl.report import TENSOR_NORM_ERROR, tensor_norm_error

    true = np.diag([0.0123, 0.0135, 0.0227])
    true[0, 1] = true[1, 0] = -0.0012
    est = true * 1.02
    est[2, 2] *= 0.97
    series = tensor_norm_error(np.stack([true, est]), true)
    assert series[0] == 0.0
    errors = identification_errors_pct(0.7, est, 0.7, true)
    assert 100 * series[1] == pytest.approx(errors["tensor_norm"])
    rows = [_row("inverse-dynamics", True, 0.0, 0.1)]
    ident = {"mass": 0.0, "principal_max": 0.0, "product_max": 0.0, "tensor_norm": 1.0}
    claims = evaluate_claims(rows, {"identification_error_pct": ident}, {}, {})
    assert any(c.claim.startswith(TENSOR_NORM_ERROR) for c in claims)
    assert "|" not in TENSOR_NORM_ERROR  # it sits in a Markdown table


def test_report_without_matplotlib_says_so_once_on_stderr(tmp_path):
    import os
    import subprocess
    import sys

    rows = tmp_path / "rows.jsonl"
    base = replace(FlightConfig(), duration_s=1.0)
    run_sweep(SweepSpec(errors=(0.0,), seeds=(0,), base=base), rows, workers=1)
    code = (
        "import sys; sys.modules['matplotlib'] = None; from sitl.cli import main; "
        f"raise SystemExit(main(['report', '--results', {str(rows)!r}, '--out-dir', "
        f"{str(tmp_path / 'r')!r}, '--workers', '1']))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
        env={**os.environ, "MAVLINK20": "1"}, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if "matplotlib" in line]
    assert len(notes) == 1 and "no figures" in notes[0]
    assert "sitl report: 100%" in proc.stderr  # and the progress bar ran to the end
    assert not list((tmp_path / "r").glob("*.png"))

"""The bench-to-flight chain as a user runs it, every step a real subprocess: ``bench emulate``
on a real pty, ``bench calibrate`` (quick windows), ``sitl serve --lockstep`` and
``companion fly`` on the calibrated file over loopback UDP."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.vehicle import family_paths, load_vehicle, save_vehicle

PERF_CHAIN = Path(__file__).resolve().parent.parent / "perf" / "perf_chain.py"
VEHICLE = "x450"
TEMPLATE_ERROR = 0.3
"""The user's template is 30 % heavy: what the calibrated file carries must be that, not
the truth (which the bench never reads), and the flight identifies the rest."""


def _perf_chain():
    spec = importlib.util.spec_from_file_location("perf_chain", PERF_CHAIN)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("perf_chain", module)  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_a_bench_calibrated_file_flies_and_the_identification_finds_the_truth(tmp_path):
    chain = _perf_chain()
    truth_path, nominal_path = family_paths(VEHICLE)
    template = load_vehicle(nominal_path).with_param_error(TEMPLATE_ERROR)
    template_path = tmp_path / "my_nominal.toml"
    save_vehicle(template, template_path)
    work = tmp_path / "bench-out"
    result = chain.cli_chain(VEHICLE, work, chain.QUICK, seed=0, duration_s=chain.FLIGHT_S,
                             nominal_path=template_path, param_error=0.0)  # fmt: skip

    # The calibrated file loads; body and geometry are the template's, the motors the bench's.
    calibrated = load_vehicle(result["vehicle"])
    truth = load_vehicle(truth_path)
    assert calibrated.mass_kg == pytest.approx(template.mass_kg)
    np.testing.assert_allclose(calibrated.inertia_kg_m2, template.inertia_kg_m2)
    np.testing.assert_allclose(calibrated.motor_positions_flu_m, template.motor_positions_flu_m)
    bench = chain.bench_errors(truth_path, result["vehicle"])
    # 100 us steps interpolate the curve linearly between steps: about 1.5 % at most.
    assert max(c["max_pct"] for c in bench["curves"].values()) < 2.5
    assert max(abs(c["mean_pct"]) for c in bench["curves"].values()) < 1.0
    assert abs(bench["k1_pct"]) < 1.0 and abs(bench["k2_pct"]) < 1.5

    # The flight completes on that file, and the identification lands near the truth.
    assert result["fly_exit"] == 0, result["fly_stderr"]
    assert result["flight"]["outcome"] == "landed and disarmed"
    error_pct = result["identification_error_pct"]
    assert error_pct["mass"] < 1.0, error_pct
    assert error_pct["principal_max"] < 3.0, error_pct
    assert error_pct["tensor_norm"] < 3.0, error_pct
    assert result["flight"]["rms_position_error_m"] < 0.05
    assert truth.mass_kg != pytest.approx(template.mass_kg)

"""`companion demo` end to end: SITL subprocess, flight, comparison with the truth, plots."""

import json
import os
import subprocess
import sys

import pytest

from companion.flightlog import read_tlog
from companion.vehicle import default_truth_path, load_vehicle


@pytest.mark.slow
def test_demo_flies_identifies_the_mass_and_writes_log_and_plots(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "companion.cli", "demo", "--json", "--duration", "4",
         "--out-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=180, env=dict(os.environ, MAVLINK20="1"),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    truth = load_vehicle(default_truth_path())
    assert result["truth"]["mass_kg"] == truth.mass_kg
    assert result["nominal"]["mass_kg"] == pytest.approx(1.3 * 0.7)
    assert {"mass", "principal_max", "product_max", "tensor_norm"} <= set(
        result["identification_error_pct"]
    )
    assert result["identification_error_pct"]["mass"] < 1.0
    # the paper's vehicle delivers every axis of the wrench the eight asks for
    assert result["saturation_s"] == {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "thrust": 0.0}
    # Identified during the climb, so even a short eight from a 30 % wrong belief is tight.
    assert result["rms_position_error_m"] < 0.02
    assert result["outcome"] == "landed and disarmed"
    for name in ("flight.tlog", "flight.csv", "trajectory.png", "identification.png"):
        path = tmp_path / name
        assert path.stat().st_size > 1000, name
    assert (tmp_path / "trajectory.png").read_bytes()[:4] == b"\x89PNG"
    # a lock-step log carries vehicle time: its span is the flight's, not the wall's
    stamps = [usec / 1e6 for usec, _ in read_tlog(tmp_path / "flight.tlog")]
    assert stamps[-1] - stamps[0] == pytest.approx(result["sim_s"], abs=0.5)


def test_identification_errors_start_from_the_wrong_belief():
    from companion.demo_cli import PRINCIPAL, PRODUCTS, relative_errors_pct

    truth = load_vehicle(default_truth_path())
    wrong = truth.with_param_error(0.3)
    i = wrong.inertia_kg_m2
    row = {
        "mass_kg": str(wrong.mass_kg),
        "Ixx_kg_m2": str(i[0, 0]), "Iyy_kg_m2": str(i[1, 1]), "Izz_kg_m2": str(i[2, 2]),
        "Ixy_kg_m2": str(i[0, 1]), "Ixz_kg_m2": str(i[0, 2]), "Iyz_kg_m2": str(i[1, 2]),
    }  # fmt: skip
    for columns in (PRINCIPAL, PRODUCTS):
        for values in relative_errors_pct([row], columns, truth).values():
            assert values[0] == pytest.approx(30.0)

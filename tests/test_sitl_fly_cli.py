"""`sitl fly` as a real subprocess: JSON summary, human summary, bad options."""

import json
import subprocess
import sys


def _sitl(*args):
    return subprocess.run(
        [sys.executable, "-m", "sitl.cli", "fly", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sitl_fly_json_prints_the_issue_fields():
    proc = _sitl("--duration", "1", "--param-error", "0.3", "--seed", "4", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("rms_position_error_m", "max_position_error_m", "sim_s", "wall_s",
                "saturation_fraction", "overruns"):  # fmt: skip
        assert isinstance(out[key], int | float)
    assert set(out["saturation_s"]) == {"roll", "pitch", "yaw", "thrust"}
    assert len(out["identified"]["inertia_kg_m2"]) == 3
    assert out["truth"]["mass_kg"] == 0.7
    assert set(out["identification_error_pct"]) >= {
        "mass",
        "principal_max",
        "product_max",
        "tensor_norm",
    }
    assert out["config"]["param_error"] == 0.3 and out["config"]["seed"] == 4
    assert out["rms_position_error_m"] < 0.2


def test_sitl_fly_prints_a_human_summary():
    proc = _sitl("--duration", "0.5", "--no-adaptive", "--controller", "state-feedback")
    assert proc.returncode == 0, proc.stderr
    assert "position error: RMS" in proc.stdout and "state-feedback (fixed)" in proc.stdout
    # the paper's rotors are no propeller's: said once, in one line
    assert proc.stderr.count("sitl fly: warning: paper_truth.toml: yaw ratio k1/k2 = 5 m") == 1
    assert "VehiclePlausibilityWarning" not in proc.stderr


def test_sitl_fly_rejects_a_bad_param_error():
    proc = _sitl("--param-error", "-1.5")
    assert proc.returncode == 2
    assert "--param-error" in proc.stderr and "Traceback" not in proc.stderr


def test_sitl_fly_takeoff_start_reports_the_takeoff_apart_from_the_eight():
    proc = _sitl("--start", "takeoff", "--duration", "1", "--seed", "2")
    assert proc.returncode == 0, proc.stderr
    assert "a take-off, not in the error below" in proc.stdout
    proc = _sitl("--start", "takeoff", "--duration", "1", "--seed", "2", "--json")
    out = json.loads(proc.stdout)
    assert out["config"]["start"] == "takeoff"
    assert out["sim_s"] > out["takeoff_s"] > 2.0

"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import subprocess
import sys
from pathlib import Path

import pytest

PERF = Path(__file__).resolve().parent.parent / "perf"
SCRIPTS = sorted(p for p in PERF.glob("*.py") if not p.name.startswith("_"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_benchmark_runs_in_smoke_mode(script):
    proc = subprocess.run(
        [sys.executable, str(script), "--smoke"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip(), "a benchmark must print its figures"


def test_identification_benchmark_judges_the_attitude_path_on_the_motor_outputs():
    script = PERF / "perf_identification.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--smoke", "--output", "attitude", "--start", "hover",
         "--turbulence", "light"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    with_outputs = next(
        x for x in lines if x.startswith("[attitude, pwm at 250 Hz") and "seed 0" in x
    )
    assert "principal max" in with_outputs and "(<= 1.0%) PASS" in with_outputs
    without = next(
        x for x in lines if x.startswith("[attitude, no motor outputs") and "seed 0" in x
    )
    assert "principal max 30.00%" in without  # mass only: the inertia stays 30 % wrong
    assert any("rms tracking with the motor outputs / without" in x for x in lines)

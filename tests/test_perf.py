"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bench.hil.build import missing_tools
from companion.vehicle import FAMILY

PERF = Path(__file__).resolve().parent.parent / "perf"
SCRIPTS = sorted(
    p for p in PERF.glob("*.py") if not p.name.startswith("_") and p.name != "perf_chain.py"
)
MUST_PRINT = {
    "perf_firmware": (
        "1 of 1 trials within 480..520 ms",
        "difference (<= 0.5 pts)",
        "cycles per wall second",
    ),
}
"""What a script's smoke run must print, beyond something (its judged figures)."""
MUST_MATCH = {
    # a row of the worst-ratio table per family member: seed 3, take-off start, a ratio for
    # each controller
    "perf_tracking": [rf"(?m)^  {name}\s+3 takeoff\s+\d+\.\d\dx\s+\d+\.\d\dx$" for name in FAMILY],
}
"""Regular expressions a script's smoke output must match."""


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_benchmark_runs_in_smoke_mode(script):
    proc = subprocess.run(
        [sys.executable, str(script), "--smoke"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip(), "a benchmark must print its figures"
    if script.stem == "perf_firmware" and missing_tools() is not None:
        pytest.skip(missing_tools())
    for text in MUST_PRINT.get(script.stem, ()):
        assert text in proc.stdout, proc.stdout
    for pattern in MUST_MATCH.get(script.stem, ()):
        assert re.search(pattern, proc.stdout), (pattern, proc.stdout)


def test_chain_benchmark_smoke_calibrates_and_flies_within_its_bounds():
    # perf_chain exits 1 in smoke mode when the curves or the mass are off its bounds.
    proc = subprocess.run(
        [sys.executable, str(PERF / "perf_chain.py"), "--smoke", "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    paper = report["vehicles"]["paper"]
    assert set(paper["bench"]["curves"]) == {"1", "2", "3", "4"}
    assert abs(paper["bench"]["k1_pct"]) < 1.0
    assert paper["flights"]["0"]["identification_error_pct"]["mass"] < 5.0


def test_identification_benchmark_smoke_prints_each_error_beside_its_floor():
    proc = subprocess.run(
        [sys.executable, str(PERF / "perf_identification.py"), "--smoke", "--vehicle", "paper"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    line = next(row for row in proc.stdout.splitlines() if "seed 0" in row)
    assert line.startswith("[paper, hover, light, seed 0, 2.0 s]")
    mass = float(re.search(r"mass ([0-9.]+)%", line).group(1))
    floor = float(re.search(r"gust-drag floor ([0-9.]+)%", line).group(1))
    # two seconds identify the mass to about the floor light gusts leave
    assert 0.0 <= floor < 1.0 and mass < 1.0
    assert "principal max" in line and "CoM offset" in line


def test_identification_benchmark_refuses_an_unknown_vehicle():
    proc = subprocess.run(
        [sys.executable, str(PERF / "perf_identification.py"), "--smoke", "--vehicle", "nope"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode != 0
    (message,) = proc.stderr.strip().splitlines()
    assert message.startswith("unknown vehicle nope; the family: ") and "paper" in message


def test_identification_benchmark_judges_the_attitude_path_on_the_motor_outputs():
    script = PERF / "perf_identification.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--smoke", "--output", "attitude", "--start", "hover",
         "--turbulence", "light"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    with_outputs = next(x for x in lines if "attitude, pwm at 250 Hz" in x and "seed 0" in x)
    assert "principal max" in with_outputs and "(<= 1.0%) PASS" in with_outputs
    without = next(x for x in lines if "attitude, no motor outputs" in x and "seed 0" in x)
    assert "principal max 30.00%" in without  # mass only: the inertia stays 30 % wrong
    assert any("rms tracking with the motor outputs / without" in x for x in lines)

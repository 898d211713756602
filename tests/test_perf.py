"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import re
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

"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from companion.vehicle import FAMILY

PERF = Path(__file__).resolve().parent.parent / "perf"
SCRIPTS = sorted(p for p in PERF.glob("*.py") if not p.name.startswith("_"))
SMOKE_OUTPUT = {
    # a row of the worst-ratio table per family member: seed 3, take-off start, a ratio for
    # each controller
    "perf_tracking": [rf"(?m)^  {name}\s+3 takeoff\s+\d+\.\d\dx\s+\d+\.\d\dx$" for name in FAMILY],
}
"""What a script's smoke output must contain (regular expressions), beyond some output."""


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_benchmark_runs_in_smoke_mode(script):
    proc = subprocess.run(
        [sys.executable, str(script), "--smoke"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip(), "a benchmark must print its figures"
    for pattern in SMOKE_OUTPUT.get(script.stem, []):
        assert re.search(pattern, proc.stdout), (pattern, proc.stdout)

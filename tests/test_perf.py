"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench.hil.build import missing_tools

PERF = Path(__file__).resolve().parent.parent / "perf"
SCRIPTS = sorted(
    p for p in PERF.glob("*.py") if not p.name.startswith("_") and p.name != "perf_chain.py"
)
MUST_PRINT = {
    "perf_firmware": ("1 of 1 trials within 480..520 ms", "cycles per wall second"),
}
"""What a script's smoke run must print, beyond something (its judged figures)."""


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
    assert paper["flights"]["0"]["mass"] < 0.05

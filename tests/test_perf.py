"""Every benchmark in perf/ runs once in its short smoke mode, so none of them can rot."""

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from pathlib import Path

import numpy as np
import pytest

from bench.hil.build import missing_tools
from companion.vehicle import FAMILY

PERF = Path(__file__).resolve().parent.parent / "perf"
SCRIPTS = sorted(
    p for p in PERF.glob("*.py") if not p.name.startswith("_") and p.name != "perf_chain.py"
)
SLOW_SMOKES = {"perf_compare"}
"""Smoke runs that take more than a few seconds (perf_compare: two runs under callgrind)."""
LONG_SMOKES = {"perf_compare", "perf_firmware", "perf_third_party", "perf_realtime"}
"""The longest smoke runs (ten to twenty seconds each on two quiet cores)."""
SMOKE_PARALLEL = 2
"""Smoke runs at a time: one a core of the two CI has."""
ALONE_SMOKES = {"perf_bench_faults", "perf_bench_fit"}
"""Smoke runs that hold the virtual rig to wall-clock windows (its samples' timeout, the
motor's stop within 0.5 s): they run with no other smoke run beside them."""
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
NUMBER = r"([-+]?[0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?)"
FIGURES: dict[str, list[tuple[str, Callable[[float], bool]]]] = {
    # (a pattern with NUMBER for one printed figure, what that figure must satisfy); the
    # judgements hold on a loaded machine: counts, simulated or deterministic figures, not
    # wall-clock rates
    "perf_bad_inputs": [
        (rf"(?m)^tracebacks\s+{NUMBER}$", lambda v: v == 0),
        (rf"(?m)^hangs\s+{NUMBER}$", lambda v: v == 0),
        (rf"(?m)^clear errors naming input\s+{NUMBER}$", lambda v: v >= 1),
    ],
    "perf_bench_faults": [
        (rf"motor stopped within 0\.5 s: {NUMBER} % of", lambda v: v == 100),
    ],
    "perf_bench_fit": [
        (rf"worst fitted thrust error over the usable range: {NUMBER} %", lambda v: 0 <= v <= 2),
    ],
    "perf_companion_lockstep": [
        (rf"real-time factor: {NUMBER}x", lambda v: v > 0),
        (rf"the rest {NUMBER} us", lambda v: v > 0),
        (rf"rms error {NUMBER} mm", lambda v: 0 < v < 20),  # lock-step: deterministic flight
    ],
    "perf_compare": [
        # this tree against itself: a deterministic workload counts the same instructions
        (rf"(?m)^  controller\s+\S+ M\s+\S+ M\s+{NUMBER}", lambda v: abs(v - 1.0) <= 0.005),
        (rf"worst instruction ratio: {NUMBER}", lambda v: abs(v - 1.0) <= 0.005),
    ],
    "perf_controller": [
        (rf"motor commands: max difference {NUMBER}", lambda v: v == 0),
        (rf"update median: {NUMBER} us", lambda v: v > 0),
    ],
    "perf_fuzz": [
        (rf"crashes: {NUMBER}", lambda v: v == 0),
        (rf"tracking rms: .* ratio {NUMBER}", lambda v: v <= 1.2),
    ],
    "perf_gcs_stream": [(rf"{NUMBER} Hz vehicle time", lambda v: v >= 2)],
    "perf_harness": [
        (
            rf"inverse-dynamics adaptive, 2 s simulated in .*; {NUMBER}x on this process's CPU",
            lambda v: v > 1,
        ),
    ],
    "perf_plant": [
        (rf"simulated 1\.0 s \({NUMBER} steps\)", lambda v: v == 1000),
        (rf"cost per physics step: {NUMBER} us", lambda v: v > 0),
    ],
    "perf_realtime": [
        (rf"real time: exit {NUMBER}", lambda v: v == 0),  # landed, however loaded the machine
        (rf"lock-step: exit 0, rms {NUMBER} mm", lambda v: 0 < v < 20),  # deterministic
    ],
    "perf_sitl_lockstep": [
        (rf"steps: {NUMBER}, simulated 1\.00 s", lambda v: v == 250),
        (rf"server CPU per period: {NUMBER} us", lambda v: v > 0),
    ],
    "perf_sweep": [
        (rf"points flown:\s+{NUMBER}", lambda v: v == 2),
        (rf"vehicle seconds:\s+{NUMBER}", lambda v: v == 2.0),
        (rf"throughput:\s+{NUMBER} vehicle-s/s", lambda v: v > 0),
    ],
    "perf_third_party": [
        (rf"\({NUMBER}% of the attacker's\)", lambda v: v == 100),
        (rf"signed accepted 50, lost {NUMBER}", lambda v: v == 0),
        (
            rf"third-party mode change: failsafe decided within 100 ms of vehicle time and exit "
            rf"non-zero in {NUMBER}/1 trials",
            lambda v: v == 1,
        ),
        (rf"mode change: .*slowest decision {NUMBER} ms", lambda v: 0 <= v <= 100),
    ],
}
"""Figures a script's smoke run must print, parsed, each with the judgement it must pass."""


def figure(pattern: str, text: str) -> float:
    """The number ``pattern`` captures in ``text`` (the first match)."""
    match = re.search(pattern, text)
    assert match, f"no {pattern!r} in:\n{text}"
    return float(match.group(1))


def test_every_benchmark_smoke_judges_a_printed_figure():
    judged = set(MUST_PRINT) | set(MUST_MATCH) | set(FIGURES)
    separate = {"perf_identification"}  # judged by its own tests below
    assert {s.stem for s in SCRIPTS} - separate <= judged


def test_a_figure_is_parsed_from_the_printed_line():
    line = "tracking rms: clean 3.8 mm, fuzzed 3.9 mm, ratio 1.026  (target <= 1.2)  PASS"
    assert figure(FIGURES["perf_fuzz"][1][0], line) == 1.026
    assert figure(rf"max difference {NUMBER}", "max difference 0.0e+00") == 0.0


def _cannot_run(script: Path) -> str | None:
    """Why ``script`` cannot run here, or None."""
    if script.stem == "perf_compare" and shutil.which("valgrind") is None:
        return "perf_compare counts instructions under valgrind, which is not installed"
    return None


def _smoke(script: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(script), "--smoke"], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def smoke_runs(request):
    """The smoke runs of the scripts whose smoke test is selected, but ALONE_SMOKES, started
    together on SMOKE_PARALLEL workers when the first such test asks: what the tests judge
    of them are counts and simulated or board time, not wall time, so sharing the cores
    changes no verdict."""
    selected = [
        item.callspec.params["script"]
        for item in request.session.items
        if item.originalname == "test_benchmark_runs_in_smoke_mode"
        and _cannot_run(item.callspec.params["script"]) is None
        and item.callspec.params["script"].stem not in ALONE_SMOKES
    ]
    # the longest first, so that the last to start are short ones
    selected.sort(key=lambda script: script.stem not in LONG_SMOKES)
    with ThreadPoolExecutor(SMOKE_PARALLEL) as pool:
        runs = {script: pool.submit(_smoke, script) for script in selected}
        yield runs
        for run in runs.values():
            run.cancel()


@pytest.mark.parametrize(
    "script",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_SMOKES else p for p in SCRIPTS],
    ids=lambda p: p.stem,
)
def test_benchmark_runs_in_smoke_mode(script, smoke_runs):
    if _cannot_run(script) is not None:
        pytest.skip(_cannot_run(script))
    if script.stem in ALONE_SMOKES:
        wait(smoke_runs.values())
        proc = _smoke(script)
    else:
        proc = smoke_runs[script].result()
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip(), "a benchmark must print its figures"
    if script.stem == "perf_firmware" and missing_tools() is not None:
        pytest.skip(missing_tools())
    for text in MUST_PRINT.get(script.stem, ()):
        assert text in proc.stdout, proc.stdout
    for pattern in MUST_MATCH.get(script.stem, ()):
        assert re.search(pattern, proc.stdout), (pattern, proc.stdout)
    for pattern, judge in FIGURES.get(script.stem, ()):
        value = figure(pattern, proc.stdout)
        assert judge(value), (pattern, value, proc.stdout)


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


def test_gust_drag_floor_counts_the_identifiers_rows_filtered_and_weighted_as_it_does():
    sys.path.insert(0, str(PERF))
    from perf_identification import gust_drag_floor

    from companion.vehicle import default_truth_path, load_vehicle

    truth = load_vehicle(default_truth_path())
    period_s, rate_hz = 0.5, 250
    t = np.arange(-250, 751) / rate_hz  # 1 s at rest on the ground, then 3 s of hover
    wind = np.zeros((t.size, 3))
    # an updraft on the ground, where the identifier takes no row, and a steady downdraft
    # over the rows (the first is the period that ends at the rows' start, t = 0)
    rows = t >= -1.0 / rate_hz
    wind[~rows, 2] = 2.0
    wind[rows, 2] = -1.0
    series = {"t_s": t, "vel_nwu_m_s": np.zeros((t.size, 3)), "euler_rad": np.zeros((t.size, 3)),
              "wind_nwu_m_s": wind}  # fmt: skip
    # at hover the rows' regressor is g H[1] and the gust drag k_z w^2 H[1], both along z:
    # whatever the filter's rise from rest and the rows' weights, the floor is k_z / (M g)
    k_z, g = truth.drag_coefficient_n_s2_m2[2], truth.gravity_m_s2
    steady = k_z / (truth.mass_kg * g)
    for lam in (1.0, 0.9):
        assert gust_drag_floor(series, truth, lam, period_s, 0.0) == pytest.approx(steady)
    # the rest on the ground would change it: a floor over the whole series is not the
    # identifier's
    whole = gust_drag_floor(series, truth, 1.0, period_s, float(t[0]))
    assert abs(whole - steady) > 0.5 * steady
    # the downdraft in the window open at the end only: forgetting weighs it more
    late = np.where((t > 2.5)[:, None], wind, 0.0)
    series["wind_nwu_m_s"] = late
    equal, forgetting = (gust_drag_floor(series, truth, lam, period_s, 0.0) for lam in (1.0, 0.9))
    assert 0.0 < equal < forgetting < steady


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
    # the slower streams are flown by default too, judged on their own targets
    slow = next(x for x in lines if "attitude, pwm at 50 Hz" in x and "seed 0" in x)
    assert "(<= 2.0%)" in slow and re.search(r"=> (PASS|FAIL)$", slow)
    assert any("attitude, rpm at 50 Hz" in x and "seed 0" in x for x in lines)
    without = next(x for x in lines if "attitude, no motor outputs" in x and "seed 0" in x)
    assert "principal max 30.00%" in without  # mass only: the inertia stays 30 % wrong
    assert not without.endswith(("PASS", "FAIL"))  # the reference, not judged
    assert sum("rms tracking with the motor outputs / without" in x for x in lines) == 3
    rows = [x for x in lines if x.startswith("| paper | attitude")]
    assert len(rows) == 3 and all(x.endswith(("PASS |", "FAIL |")) for x in rows)

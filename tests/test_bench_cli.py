"""The ``bench`` commands as real subprocesses against ``bench emulate`` on a real pty."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from bad_input_cases import Case, run_cases_in_one_process
from waiting import WAIT_S, wait_for

from bench.client import BenchClient, Limits
from bench.rig import RigOptions, VirtualRig
from bench.sensor_cal import run_sensor_cal, save_calibration
from companion.vehicle import MotorCurve, default_truth_path, load_vehicle, save_vehicle

BENCH = [sys.executable, "-m", "bench.cli"]
FAST_SWEEP = ["--pwm-step", "100", "--settle", "0.03", "--average", "0.03", "--tare", "0.03"]
QUIET_BOARD_S = 30.0
"""The host-time timeouts for a silent board (the handshake, a sample, a reply), lengthened
in these tests: a board that is only waiting for a core on a busy machine is not the fault
they guard against (tests/test_bench_client.py and perf_bench_faults.py time those)."""
FAST_LINK = [
    "--slew", "8000", "--stream-period-ms", "2", "--ready-timeout", f"{QUIET_BOARD_S:g}",
    "--sample-timeout", f"{QUIET_BOARD_S:g}", "--reply-timeout", f"{QUIET_BOARD_S:g}",
]  # fmt: skip


@pytest.fixture
def emulator(tmp_path):
    """Start ``bench emulate --json``; yield (info, events path); stop it with SIGTERM."""
    procs = []

    def start(*extra):
        events = tmp_path / f"events{len(procs)}.jsonl"
        proc = subprocess.Popen(
            [*BENCH, "emulate", "--json", "--time-scale", "10", "--events", str(events), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(proc)
        info = json.loads(proc.stdout.readline())
        return info, events

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0, proc.stderr.read()


def _events(path):
    """The rig's events so far (a line it is still writing is left for the next read)."""
    return [json.loads(line) for line in path.read_text().splitlines(keepends=True)
            if line.endswith("\n")]  # fmt: skip


def _wait_events(path, wanted, wait_s=WAIT_S):
    """The rig's recorded events that ``wanted`` accepts, polled until there is one (the
    rig writes them from its own process) or ``wait_s`` passes."""
    return wait_for(
        lambda: [e for e in _events(path) if wanted(e)] if path.exists() else [], wait_s
    )


@pytest.fixture(scope="module")
def cal_file(tmp_path_factory):
    """A sensor calibration of the default rig (seed 1), made in-process."""
    path = tmp_path_factory.mktemp("cal") / "sensor_cal.json"
    vehicle = load_vehicle(default_truth_path())
    with (
        VirtualRig(vehicle, RigOptions(time_scale=10)) as rig,
        BenchClient.open(
            rig.port, Limits(), log=lambda t: None, sample_timeout_s=QUIET_BOARD_S
        ) as client,
    ):
        client.stream(2)
        save_calibration(run_sensor_cal(client, settle_s=0.02, average_s=0.03), path)
    return path


def test_emulate_prints_its_port_and_the_truth_grid(emulator):
    info, _ = emulator()
    assert info["port"].startswith("/dev/")
    vehicle = load_vehicle(default_truth_path())
    for m in vehicle.motors:
        expected = [m.curve.thrust_at_pwm_n(p) for p in range(1100, 2001, 100)]
        assert info["truth_thrust_n"][str(m.index)] == pytest.approx(expected)


def _emulate_and_calibrate(out, emulate_args, calibrate_args):
    """``bench calibrate --json`` against a ``bench emulate --json`` subprocess: (the
    rig's JSON line, the calibration's JSON)."""
    emu = subprocess.Popen(
        [*BENCH, "emulate", "--json", *emulate_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        info = json.loads(emu.stdout.readline())
        proc = subprocess.run(
            [*BENCH, "calibrate", "--port", info["port"], "--yes", "--json", "--out-dir", str(out),
             *calibrate_args, *FAST_LINK],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        emu.send_signal(signal.SIGTERM)
        assert emu.wait(timeout=5) == 0
    assert proc.returncode == 0, proc.stderr
    return info, json.loads(proc.stdout)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """``bench calibrate --json`` against a ``bench emulate`` subprocess: (truth, report, dir)."""
    out = tmp_path_factory.mktemp("calibrate") / "out"
    info, report = _emulate_and_calibrate(
        out, ["--time-scale", "10"], ["--cal-settle", "0.02", "--cal-average", "0.03", *FAST_SWEEP]
    )
    return info, report, out


def test_calibrate_recovers_the_rigs_thrust_curves_within_2_percent(calibrated):
    info, report, out = calibrated
    grid = np.array(report["pwm_grid_us"])
    for m in "1234":
        got = report["motors"][m]
        lo, hi = got["usable_range_pwm_us"]
        assert lo == 1100 and hi > 1900
        use = (grid >= lo) & (grid <= hi)
        truth = np.array(info["truth_thrust_n"][m])[use]
        fitted = np.array(got["thrust_n_at_pwm"])[use]
        assert np.max(np.abs(fitted / truth - 1)) < 0.02, (m, fitted / truth - 1)
        assert got["k2_n_s2"] == pytest.approx(info["truth_k2_n_s2"][m], rel=0.02)
    vehicle = load_vehicle(report["files"]["vehicle"])
    curve = vehicle.motors[0].curve
    assert curve.thrust_at_pwm_n(1500.0) == pytest.approx(info["truth_thrust_n"]["1"][4], rel=0.02)
    for key in ("ardupilot", "px4", "fit", "sensor_cal", "sweep_csv", "plot_motor_1"):
        assert (out / report["files"][key].split("/")[-1]).exists()
    assert "MOT_THST_EXPO" in (out / "ardupilot.parm").read_text()
    assert "THR_MDL_FAC" in (out / "px4.params").read_text()


def test_fit_alone_rewrites_the_outputs_from_the_sweep_log(calibrated, tmp_path):
    _, report, out = calibrated
    proc = subprocess.run(
        [*BENCH, "fit", "--csv", str(out / "sweep.csv"), "--out-dir", str(tmp_path),
         "--no-plots", "--json"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    again = json.loads(proc.stdout)
    for m in "1234":
        assert again["motors"][m]["thrust_n_at_pwm"] == pytest.approx(
            report["motors"][m]["thrust_n_at_pwm"]
        )
        ci = again["motors"][m]["curved_params"]["thrust_1500_us_n"]["ci95"]
        assert ci[0] < again["motors"][m]["curved_params"]["thrust_1500_us_n"]["value"] < ci[1]
    assert load_vehicle(tmp_path / "vehicle.toml").name.endswith("-bench")
    assert not list(tmp_path.glob("*.png"))
    # the measured k1 with its uncertainty, in the file, the JSON and the console
    k1_std_pct = load_vehicle(tmp_path / "vehicle.toml").k1_std_pct
    assert k1_std_pct is not None and 0.0 < k1_std_pct < 1.0
    assert again["vehicle"]["k1_std_pct"] == pytest.approx(k1_std_pct)
    assert f"+- {k1_std_pct:.3f} %" in proc.stderr


def test_fit_without_matplotlib_says_so_once_and_writes_the_rest(calibrated, tmp_path):
    _, _, out = calibrated
    code = (
        "import sys; sys.modules['matplotlib'] = None; from bench.cli import main; "
        f"raise SystemExit(main(['fit', '--csv', {str(out / 'sweep.csv')!r}, '--out-dir', "
        f"{str(tmp_path)!r}]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if "matplotlib" in line]
    assert notes == ["bench: no plots: matplotlib is not installed; pip install 'asymquad[plots]'"]
    assert (tmp_path / "vehicle.toml").exists() and not list(tmp_path.glob("*.png"))


def test_the_companion_flies_the_sitl_on_the_benchs_vehicle_file(calibrated, tmp_path):
    from sitl.harness import FlightConfig, run_flight

    _, report, _ = calibrated
    bench_file = report["files"]["vehicle"]
    flown = run_flight(
        FlightConfig(adaptive=False, duration_s=4.0, seed=1, nominal_path=bench_file)
    )
    # Control: the same belief with every thrust curve 15 % too strong.
    base = load_vehicle(bench_file)
    wrong = base.with_motor_curves(
        {m.index: MotorCurve(m.curve.pwm_us, 1.15 * m.curve.thrust_n) for m in base.motors}
    )
    save_vehicle(wrong, tmp_path / "wrong.toml")
    control = run_flight(
        FlightConfig(
            adaptive=False, duration_s=4.0, seed=1, nominal_path=str(tmp_path / "wrong.toml")
        )
    )
    assert flown.summary["rms_position_error_m"] < 0.01
    assert control.summary["rms_position_error_m"] > 5 * flown.summary["rms_position_error_m"]


def _wait_running(csv_path):
    running = wait_for(lambda: csv_path.exists() and ",avg," in csv_path.read_text())
    assert running, "the sweep never reached a step"


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_mid_sweep_stops_the_motor_within_half_a_second(
    emulator, cal_file, tmp_path, sig, code
):
    info, events = emulator()
    csv_path = tmp_path / "sweep.csv"
    # steps of 25 us: about 5 s of sweep, so that a busy machine's late poll still signals
    # a running sweep (steps of 100 us are done in 1.4 s)
    proc = subprocess.Popen(
        [*BENCH, "sweep", "--port", info["port"], "--yes", "--sensor-cal", str(cal_file),
         "--csv", str(csv_path), "--motors", "1", *FAST_SWEEP, "--pwm-step", "25",
         *FAST_LINK],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _wait_running(csv_path)
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=10)
    exited = time.monotonic()
    assert proc.returncode == code, err
    assert "motor stopped" in err
    stops = _wait_events(events, lambda e: e["kind"] == "motor_stop" and e["mono_s"] >= sent)
    # the sweep stopped it itself on the signal, before it exited: neither the board's
    # watchdog (500 ms without a host line) nor the port closing did (the stop's latency,
    # a wall-clock figure, is perf_bench_faults.py's)
    assert stops[0]["mono_s"] <= exited
    assert stops[0]["cause"] in ("pwm_min", "disarm")
    assert not _wait_events(events, lambda e: e["kind"] == "watchdog", wait_s=0.0)


def test_arming_refused_at_the_prompt_spins_nothing(emulator, cal_file, tmp_path):
    info, events = emulator()
    proc = subprocess.run(
        [*BENCH, "sweep", "--port", info["port"], "--sensor-cal", str(cal_file),
         "--csv", str(tmp_path / "s.csv"), *FAST_LINK],
        input="no\n", capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert proc.returncode == 3
    assert "type yes" in proc.stderr and "not confirmed" in proc.stderr
    assert not [e for e in _events(events) if e["kind"] == "arm"]


def test_bad_input_is_a_clear_error(tmp_path):
    calibrate = ("calibrate", "--port", "/nonexistent/tty", "--yes")
    cases = [  # (arguments, exit codes, words on stderr)
        (("fit", "--csv", "/nonexistent/sweep.csv"), (1,), "cannot read"),
        (("wobble",), (2,), "unknown command"),
        (("emulate", "--fault", "fire@1"), (2,), "choose from"),
        (("emulate", "--firmware", "--lockstep"), (2,), "--lockstep: the Python rig's"),
        ((*calibrate, "--window-clock", "wall"), (1, 2), "invalid choice"),
        ((*calibrate, "--dwell", "-1"), (1, 2), "must be a finite number >= 0"),
        ((*calibrate, "--dwell", "5", "--dwell-pwm", "2100"), (1, 2), "outside the sweep's range"),
    ]
    # all through `bench`'s main(argv) in one fresh interpreter (tests/bad_input_cases.py)
    table = [Case(" ".join(args), "bench", args, words) for args, _, words in cases]
    for (args, codes, words), proc in zip(
        cases, run_cases_in_one_process(table, tmp_path), strict=True
    ):
        assert proc.exit_code in codes and words in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
        if args[0] == "calibrate":
            assert len(proc.stderr.strip().splitlines()) <= 3, proc.stderr


@pytest.mark.slow
def test_a_lockstep_calibration_with_a_dwell_takes_the_creep_out(tmp_path):
    # At 60x the FSR-402's 60 s creep time constant is 1 s of board time.
    out = tmp_path / "out"
    info, _ = _emulate_and_calibrate(
        out, ["--time-scale", "60", "--lockstep"],
        ["--window-clock", "step", "--motors", "1", "--dwell", "1.5", "--pwm-step", "200",
         "--no-plots", "--settle", "0.03", "--average", "0.03", "--tare", "0.03",
         "--cal-settle", "0.03", "--cal-average", "0.03"],
    )  # fmt: skip
    assert info["lockstep"] is True
    motor = json.loads((out / "fit.json").read_text())["motors"]["1"]
    assert motor["creep"]["kappa"] == pytest.approx(0.02, rel=0.15)
    assert not any("not taken out" in w for w in motor["warnings"])
    cal = json.loads((out / "sensor_cal.json").read_text())
    assert len(cal["points"]) == 15 and cal["points"][1]["placed_s"] > 0

"""A user's mistakes with addresses, ports, paths and flags, across the three CLIs: each ends
in a non-zero exit and a message naming the input, never a traceback. The table runs through
the scripts' main(argv) in one fresh interpreter; the other tests run the real scripts.

(Bad values and bad vehicle-file contents are tests/test_bad_inputs.py's table.)
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from bad_input_cases import Case, Outcome, run_cases_in_one_process

ENV = {**os.environ, "MAVLINK20": "1"}
MISSING = "/nonexistent-asymquad/none"
TIMEOUT_S = 60


def _bound_udp_port() -> tuple[socket.socket, int]:
    """A loopback UDP port held open, so binding it again fails."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock, sock.getsockname()[1]


def _sensor_cal(path: Path) -> Path:
    """A valid (if made-up) sensor calibration file, so the port is what is wrong."""
    from bench.fsr import PowerLawFit
    from bench.sensor_cal import SensorCalibration, save_calibration

    fit = PowerLawFit(10.0, -1.0, 0.01, 0.02, 5, 1e6)
    save_calibration(SensorCalibration(10_000, 1023, (fit,) * 8, (50.0, 100.0)), path)
    return path


def _cases(tmp: Path, busy_port: int) -> list[tuple[str, list[str], str]]:
    """(id, argv, text the message must contain)."""
    a_file = tmp / "a-file"
    a_file.write_text("x\n")
    garbage = tmp / "garbage.jsonl"
    garbage.write_text("this is not json\n")
    garbage_csv = tmp / "garbage.csv"
    garbage_csv.write_text("a,b\n1,2\n")
    existing_csv = tmp / "existing.csv"
    existing_csv.write_text("t_s\n0\n")
    cal = _sensor_cal(tmp / "cal.json")
    nope = str(tmp / "nope.toml")
    return [
        # companion fly: addresses and ports
        ("fly-port-too-big", ["companion", "fly", "--connect", "udpin:0.0.0.0:99999"], "99999"),
        ("fly-port-negative", ["companion", "fly", "--connect", "udpin:0.0.0.0:-1"], "-1"),
        ("fly-port-not-number", ["companion", "fly", "--connect", "udpin:127.0.0.1:abc"], "abc"),
        ("fly-port-missing", ["companion", "fly", "--connect", "udpin:127.0.0.1"], "udpin:127.0.0.1"),
        ("fly-bad-host", ["companion", "fly", "--connect", "udpin:no-such-host.invalid:14540"], "no-such-host.invalid"),
        ("fly-port-busy", ["companion", "fly", "--connect", f"udpin:127.0.0.1:{busy_port}"], str(busy_port)),
        ("fly-udpout-port-zero", ["companion", "fly", "--connect", "udpout:127.0.0.1:0"], "udpout:127.0.0.1:0"),
        ("fly-no-serial-device", ["companion", "fly", "--connect", "/dev/nonexistent-tty"], "/dev/nonexistent-tty"),
        ("fly-unknown-scheme", ["companion", "fly", "--connect", "http://127.0.0.1:80"], "http://127.0.0.1:80"),
        ("fly-baud-not-number", ["companion", "fly", "--baud", "fast"], "fast"),
        # companion fly: paths and flags
        ("fly-nominal-missing", ["companion", "fly", "--nominal", nope], "nope.toml"),
        ("fly-nominal-is-dir", ["companion", "fly", "--nominal", str(tmp)], str(tmp)),
        ("fly-old-vehicle-missing", ["companion", "fly", "--vehicle", nope], "nope.toml"),
        ("fly-log-under-a-file", ["companion", "fly", "--log", str(a_file / "flight")], str(a_file)),
        ("fly-unknown-flag", ["companion", "fly", "--bogus"], "--bogus"),
        ("fly-abbreviated-flag", ["companion", "fly", "--nom", nope], "--nom"),
        ("fly-controller-module-missing", ["companion", "fly", "--controller", "no_such_mod:make"], "no_such_mod"),
        # companion demo
        ("demo-out-dir-is-file", ["companion", "demo", "--out-dir", str(a_file / "sub")], str(a_file)),
        ("demo-truth-missing", ["companion", "demo", "--truth", nope, "--out-dir", str(tmp / "d")], "nope.toml"),
        ("demo-unknown-flag", ["companion", "demo", "--out", str(tmp), "--plots"], "--plots"),
        ("companion-unknown-command", ["companion", "flyy"], "flyy"),
        # sitl serve: endpoints
        ("serve-port-too-big", ["sitl", "serve", "--mavlink", "udpin:127.0.0.1:99999"], "99999"),
        ("serve-udpout-port-zero", ["sitl", "serve", "--mavlink", "udpout:127.0.0.1:0"], "udpout:127.0.0.1:0"),
        ("serve-tcp-endpoint", ["sitl", "serve", "--mavlink", "tcp:127.0.0.1:5760"], "tcp:127.0.0.1:5760"),
        ("serve-bad-host", ["sitl", "serve", "--mavlink", "udpin:no-such-host.invalid:14540"], "no-such-host.invalid"),
        ("serve-port-busy", ["sitl", "serve", "--mavlink", f"udpin:127.0.0.1:{busy_port}"], str(busy_port)),
        ("serve-truth-missing", ["sitl", "serve", "--truth", nope], "nope.toml"),
        ("serve-param-no-value", ["sitl", "serve", "--param", "MPC_XY_P"], "MPC_XY_P"),
        # sitl fly, sweep, report: paths and flags
        ("sitl-fly-truth-missing", ["sitl", "fly", "--truth", nope, "--duration", "1"], "nope.toml"),
        ("sitl-fly-nominal-is-dir", ["sitl", "fly", "--nominal", str(tmp), "--duration", "1"], str(tmp)),
        ("sweep-truth-missing-pool", ["sitl", "sweep", "--truth", nope, "--workers", "2", "--param-errors", "0", "--seeds", "1", "--controllers", "inverse-dynamics", "--adaptive", "on", "--results", str(tmp / "s2.jsonl")], "nope.toml"),
        ("sweep-truth-missing-inline", ["sitl", "sweep", "--vehicle", nope, "--workers", "1", "--param-errors", "0", "--seeds", "1", "--results", str(tmp / "s1.jsonl")], "nope.toml"),
        ("sweep-results-under-a-file", ["sitl", "sweep", "--param-errors", "0", "--seeds", "1", "--duration", "1", "--results", str(a_file / "s.jsonl")], str(a_file)),
        ("sweep-results-is-dir", ["sitl", "sweep", "--param-errors", "0", "--seeds", "1", "--duration", "1", "--results", str(tmp)], str(tmp)),
        ("sweep-errors-not-numbers", ["sitl", "sweep", "--param-errors", "a,b"], "a,b"),
        ("sweep-abbreviated-flag", ["sitl", "sweep", "--out", "attitude"], "--out"),
        ("sweep-scheduler-not-address", ["sitl", "sweep", "--scheduler", "nowhere", "--param-errors", "0", "--seeds", "1", "--results", str(tmp / "s3.jsonl")], "nowhere"),
        ("report-results-missing", ["sitl", "report", "--results", f"{MISSING}.jsonl"], MISSING),
        ("report-results-garbage", ["sitl", "report", "--results", str(garbage), "--out-dir", str(tmp / "r")], str(garbage)),
        ("report-out-dir-is-file", ["sitl", "report", "--results", str(garbage), "--out-dir", str(a_file)], str(a_file)),
        ("sitl-unknown-command", ["sitl", "serv"], "serv"),
        # bench: ports and paths
        ("bench-sweep-no-port", ["bench", "sweep", "--port", "/dev/nonexistent-tty", "--sensor-cal", str(cal), "--csv", str(tmp / "new.csv")], "/dev/nonexistent-tty"),
        ("bench-sweep-csv-exists", ["bench", "sweep", "--port", "/dev/nonexistent-tty", "--sensor-cal", str(cal), "--csv", str(existing_csv)], str(existing_csv)),
        ("bench-sweep-sensor-cal-missing", ["bench", "sweep", "--port", "/dev/nonexistent-tty", "--sensor-cal", f"{MISSING}.json", "--csv", str(tmp / "n2.csv")], MISSING),
        ("bench-sensor-cal-no-port", ["bench", "sensor-cal", "--port", "/dev/nonexistent-tty", "--sensor-cal", str(tmp / "c.json")], "/dev/nonexistent-tty"),
        ("bench-sensor-cal-port-is-file", ["bench", "sensor-cal", "--port", str(a_file), "--sensor-cal", str(tmp / "c2.json")], str(a_file)),
        ("bench-calibrate-no-port", ["bench", "calibrate", "--port", "/dev/nonexistent-tty", "--out-dir", str(tmp / "cal")], "/dev/nonexistent-tty"),
        ("bench-fit-csv-missing", ["bench", "fit", "--csv", f"{MISSING}.csv", "--out-dir", str(tmp / "f")], MISSING),
        ("bench-fit-csv-garbage", ["bench", "fit", "--csv", str(garbage_csv), "--out-dir", str(tmp / "f2")], str(garbage_csv)),
        ("bench-fit-nominal-missing", ["bench", "fit", "--csv", str(garbage_csv), "--nominal", nope, "--out-dir", str(tmp / "f3")], "nope.toml"),
        ("bench-emulate-truth-missing", ["bench", "emulate", "--truth", nope], "nope.toml"),
        ("bench-port-flag-missing", ["bench", "sweep", "--sensor-cal", str(cal)], "--port"),
        ("bench-unknown-command", ["bench", "fitt"], "fitt"),
    ]  # fmt: skip


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    prog, *rest = argv
    return subprocess.run(
        [sys.executable, "-m", f"{prog}.cli", *rest],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        timeout=TIMEOUT_S,
        check=False,
    )


def _case_ids() -> list[str]:
    return [case[0] for case in _cases(Path("/tmp"), 1)]


def test_the_table_has_at_least_thirty_bad_inputs():
    assert len(_case_ids()) >= 30
    assert len(set(_case_ids())) == len(_case_ids())


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[str, Outcome]]:
    """Each case's id: (the text its message must contain, how it ended), the whole table
    run through the scripts' main(argv) in one fresh interpreter (tests/bad_input_cases.py)
    working in the cases' directory, while a port is held busy."""
    tmp = tmp_path_factory.mktemp("cli_errors")
    sock, busy_port = _bound_udp_port()
    try:
        cases = _cases(tmp, busy_port)
        table = [Case(case_id, prog, tuple(rest), named) for case_id, (prog, *rest), named in cases]
        ended = run_cases_in_one_process(table, tmp, TIMEOUT_S)
    finally:
        sock.close()
    return {case_id: (named, o) for (case_id, _, named), o in zip(cases, ended, strict=True)}


@pytest.mark.parametrize("case_id", _case_ids())
def test_bad_input_is_one_line_and_a_nonzero_exit(case_id, outcomes):
    named, proc = outcomes[case_id]
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.exit_code not in (None, 0), (proc.stdout, proc.stderr)
    message = [line for line in proc.stderr.splitlines() if "error" in line or named in line]
    assert any(named in line for line in message), proc.stderr
    assert proc.stdout.strip() == "" or proc.exit_code == 2, proc.stdout


def test_sweep_on_a_bad_vehicle_leaves_no_empty_results_file(tmp_path):
    results = tmp_path / "s.jsonl"
    proc = _run(
        ["sitl", "sweep", "--truth", str(tmp_path / "nope.toml"), "--workers", "2",
         "--param-errors", "0", "--seeds", "1", "--results", str(results)],
        tmp_path,
    )  # fmt: skip
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert not results.exists()


def test_fly_without_a_vehicle_says_at_once_what_it_waits_for_and_prints_no_empty_summary(
    tmp_path,
):
    sock, port = _bound_udp_port()
    sock.close()  # a port free now, for the companion to listen on
    proc = _run(
        ["companion", "fly", "--connect", f"udpin:127.0.0.1:{port}", "--wait", "1"], tmp_path
    )
    waiting = next(line for line in proc.stderr.splitlines() if "waiting" in line)
    assert f"waiting up to 1 s for a vehicle heartbeat on 127.0.0.1:{port}" in waiting
    assert "the vehicle must send first" in waiting and f"udpout:127.0.0.1:{port}" in waiting
    assert proc.returncode != 0 and proc.stdout == ""
    assert "n/a" not in proc.stderr and "nothing flown" in proc.stderr.splitlines()[-1]

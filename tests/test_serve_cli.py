"""``sitl serve`` as a real subprocess: ready line, endpoints, duration, errors."""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from bad_input_cases import Case, run_cases_in_one_process
from pymavlink import mavutil

from companion.signing import LinkSigning, write_key

mavlink = mavutil.mavlink
READY_TIMEOUT_S = 20.0


def _serve(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _ready_line(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT_S)
    assert ready, "no ready line"
    return proc.stdout.readline()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_prints_a_json_ready_line_answers_and_exits_after_its_duration():
    proc = _serve("--mavlink", "udpin:127.0.0.1:0", "--json", "--duration", "3", "--speed", "3")
    try:
        ready = json.loads(_ready_line(proc))
        assert ready["ready"] is True and ready["system_id"] == 1
        port = int(ready["endpoints"][0].rsplit(":", 1)[1])
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        conn.close()
        assert proc.wait(timeout=10) == 0
        assert "stopped at t=3.000 s simulated" in proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()


def test_serve_pushes_to_a_udpout_endpoint_like_px4_and_stops_on_sigterm():
    port = _free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    proc = _serve("--mavlink", f"udpout:127.0.0.1:{port}", "--lockstep", "--start-airborne")
    try:
        line = _ready_line(proc)
        assert line.startswith("sitl: ready udpout:127.0.0.1:") and "lockstep 250 Hz" in line
        hb = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        proc.terminate()
        assert proc.wait(timeout=10) == 0
    finally:
        listener.close()
        proc.kill()
        proc.wait()


def test_serve_refuses_bad_options_with_a_clear_message(tmp_path):
    open_key = tmp_path / "open.key"
    open_key.write_text("ab" * 32)
    open_key.chmod(0o644)
    cases = [
        (["--signing-key", str(open_key)], "let group or others read it; run: chmod 600"),
        (["--signing-key", str(tmp_path / "none.key")], "no such file"),
        (["--trust-sysid", "0"], "trusted system id must be 1..255"),
        (["--trust-sysid", "300"], "trusted system id must be 1..255"),
        (["--mavlink", "serial:/dev/null"], "expected udpin:HOST:PORT"),
        (["--param", "NO_SUCH=1"], "unknown parameter NO_SUCH"),
        (["--param", "COM_OF_LOSS_T=-5"], "COM_OF_LOSS_T must be in"),
        (["--truth", "/nonexistent/vehicle.toml"], "cannot read"),
        (["--speed", "0"], "--speed: must be"),
    ]
    # all through `sitl`'s main(argv) in one fresh interpreter (tests/bad_input_cases.py)
    table = [Case(" ".join(args), "sitl", ("serve", *args), message) for args, message in cases]
    for (args, message), proc in zip(cases, run_cases_in_one_process(table, tmp_path), strict=True):
        assert proc.exit_code == 2, (args, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)
        assert proc.stdout == ""
        # one error line (after argparse's usage line for its own checks), never a traceback
        assert "Traceback" not in proc.stderr, (args, proc.stderr)
        last = proc.stderr.strip().splitlines()[-1]
        assert last.startswith("sitl serve: error: ") and message in last, (args, proc.stderr)


def test_serve_signs_trusts_and_reports_refusals_by_kind_in_its_json_summary(tmp_path):
    key = bytes(range(7, 39))
    key_file = tmp_path / "link.key"
    write_key(key_file, key)
    proc = _serve(
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--json",
        "--duration",
        "4",
        "--speed",
        "2",
        "--trust-sysid",
        "255",
        "--signing-key",
        str(key_file),
    )
    try:
        ready = json.loads(_ready_line(proc))
        assert ready["signing"] is True and ready["trusted_sysids"] == [255]
        port = int(ready["endpoints"][0].rsplit(":", 1)[1])
        conns = {
            name: mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid)
            for name, sysid in (("owner", 255), ("plain", 255), ("foreign", 66))
        }
        LinkSigning(key).attach(conns["owner"].mav, link_id=1, unix_time_s=time.time())
        LinkSigning(key).attach(conns["foreign"].mav, link_id=2, unix_time_s=time.time())
        for conn in conns.values():
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conns["owner"].recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None and hb._signed
        # signed but from a foreign system id: denied
        conns["foreign"].mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = conns["foreign"].recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
        assert proc.wait(timeout=15) == 0
        summary = json.loads(proc.stdout.readline())
        stats = summary["stats"]
        assert summary["stopped"] is True and summary["t_s"] == 4.0
        assert stats["untrusted"] == 2  # the foreign heartbeat and command
        assert stats["signing"]["unsigned"] == 1 and stats["signing"]["accepted"] >= 3
        for conn in conns.values():
            conn.close()
    finally:
        proc.kill()
        proc.wait()

"""The flight log: a tlog pymavlink reads, a CSV table, flushed so a kill loses < 0.1 s."""

import csv
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from companion.flightlog import (
    TABLE_COLUMNS,
    FlightLog,
    FlightLogError,
    TableRow,
    TlogWriter,
    log_paths,
    read_table,
    read_tlog,
)

mavlink = mavutil.mavlink


def _row(t: float, event: str = "") -> TableRow:
    z3 = np.zeros(3)
    return TableRow(
        t_s=t,
        phase="trajectory",
        ref_pos_nwu_m=np.array([1.0, 2.0, 3.0]),
        ref_vel_nwu_m_s=z3,
        ref_yaw_rad=0.1,
        pos_nwu_m=np.array([1.1, 2.1, 3.1]),
        vel_nwu_m_s=z3,
        euler_rad=z3,
        rate_flu_rad_s=z3,
        thrust_n=6.9,
        torque_flu_n_m=z3,
        motor_thrust_n=np.full(4, 1.7),
        commands=np.full(4, 0.4),
        thrust_norm=0.3,
        q_target_nwu_flu=np.array([1.0, 0, 0, 0]),
        saturated=np.array([False, True, False, False]),
        mass_kg=0.7,
        inertia_kg_m2=np.diag([0.0123, 0.0135, 0.0227]),
        p_diagonal=np.arange(7.0),
        healthy=True,
        event=event,
    )


def _packets():
    mav = mavlink.MAVLink(None, 1, 1)
    msgs = [
        mav.heartbeat_encode(2, 12, 0, 0, 3),
        mav.attitude_encode(1000, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0),
        mav.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0),
    ]
    return [m.pack(mav) for m in msgs]


def test_tlog_is_read_back_by_pymavlink_with_its_timestamps(tmp_path):
    path = tmp_path / "f.tlog"
    writer = TlogWriter(path)
    t0 = 1_700_000_000.0
    for i, pkt in enumerate(_packets()):
        writer.write(pkt, t0 + i)
    writer.close()
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := log.recv_match()) is not None:
        got.append((msg.get_type(), round(msg._timestamp)))
    assert got == [("HEARTBEAT", t0), ("ATTITUDE", t0 + 1), ("LOCAL_POSITION_NED", t0 + 2)]
    assert [p for _, p in read_tlog(path)] == _packets()


def test_mavlogdump_prints_the_tlog(tmp_path):
    path = tmp_path / "f.tlog"
    writer = TlogWriter(path)
    for pkt in _packets():
        writer.write(pkt, time.time())
    writer.close()
    tool = os.path.join(os.path.dirname(mavutil.__file__), "tools", "mavlogdump.py")
    out = subprocess.run(
        [sys.executable, tool, "--types", "ATTITUDE", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, MAVLINK20="1"),
    )
    assert out.returncode == 0, out.stderr
    assert "ATTITUDE" in out.stdout and "pitch : -0.2" in out.stdout


def test_table_has_the_header_and_one_row_per_tick(tmp_path):
    log = FlightLog(tmp_path / "flight")
    for k in range(3):
        log.row(_row(k * 0.004, "stale telemetry" if k == 2 else ""), now_s=0.0)
    log.close()
    rows = read_table(tmp_path / "flight.csv")
    assert list(rows[0]) == list(TABLE_COLUMNS)
    assert [float(r["t_s"]) for r in rows] == [0.0, 0.004, 0.008]
    assert rows[0]["sat2"] == "1" and rows[0]["sat1"] == "0"
    assert float(rows[0]["P_M"]) == 6.0 and float(rows[0]["Izz_kg_m2"]) == 0.0227
    assert rows[2]["event"] == "stale telemetry"


def test_a_truncated_last_line_is_dropped_not_misread(tmp_path):
    log = FlightLog(tmp_path / "flight")
    log.row(_row(0.0), now_s=0.0)
    log.close()
    with open(tmp_path / "flight.csv", "a") as f:
        f.write("0.004,trajectory,1.0,2")
    assert len(read_table(tmp_path / "flight.csv")) == 1


def test_writes_are_flushed_after_the_interval_of_the_callers_clock(tmp_path):
    log = FlightLog(tmp_path / "flight", flush_interval_s=0.05)
    log.row(_row(0.0), now_s=10.0)  # first write flushes at once
    log.row(_row(0.004), now_s=10.01)
    assert len(read_table(tmp_path / "flight.csv")) == 1
    log.poll(10.06)
    assert len(read_table(tmp_path / "flight.csv")) == 2
    log.close()


def test_log_paths_drop_a_known_suffix(tmp_path):
    assert log_paths(tmp_path / "a.tlog") == (tmp_path / "a.tlog", tmp_path / "a.csv")
    assert log_paths(tmp_path / "b") == (tmp_path / "b.tlog", tmp_path / "b.csv")


def test_an_unwritable_log_is_a_clear_error(tmp_path):
    with pytest.raises(FlightLogError, match="cannot create"):
        FlightLog(tmp_path / "missing-dir" / "flight")


WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {tests!r})
    from test_flightlog import _row, _packets
    from companion.flightlog import FlightLog
    log = FlightLog({base!r})
    pkt = _packets()[1]
    t0 = time.monotonic()
    k = 0
    while True:
        now = time.monotonic()
        log.row(_row(now), now)
        log.packet(pkt, time.time(), now)
        log.poll(now)
        k += 1
        if k % 20 == 0:
            print(now - t0, flush=True)
        time.sleep(0.001)
    """
)


def test_a_killed_writer_loses_at_most_the_last_tenth_of_a_second(tmp_path):
    base = tmp_path / "flight"
    code = WRITER.format(tests=os.path.dirname(__file__), base=str(base))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        lines = 0
        last_reported = None
        while lines < 15:
            line = proc.stdout.readline()
            assert line, "writer died"
            last_reported = float(line)
            lines += 1
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = read_table(base.with_suffix(".csv"))
    assert rows, "nothing reached the disk"
    first = float(rows[0]["t_s"])
    last_on_disk = float(rows[-1]["t_s"]) - first
    # Everything written more than 0.1 s before the last report is on disk.
    assert last_on_disk >= last_reported - 0.1
    packets = list(read_tlog(base.with_suffix(".tlog")))
    assert len(packets) >= len(rows) - 100


def test_rows_reach_the_disk_within_a_tenth_of_a_second_of_the_callers_clock(tmp_path):
    log = FlightLog(tmp_path / "flight")
    try:
        log.row(_row(0.0), 0.0)
        log.poll(0.0)
        log.row(_row(0.004), 0.004)
        log.packet(_packets()[1], 1000.0, 0.004)
        log.poll(0.1)
        # read by another handle while the log is still open, as after a SIGKILL
        assert [float(r["t_s"]) for r in read_table(tmp_path / "flight.csv")] == [0.0, 0.004]
        assert len(list(read_tlog(tmp_path / "flight.tlog"))) == 1
    finally:
        log.close()


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=20),
)
def test_a_fast_row_reads_back_as_the_cells(values, event):
    row = _row(0.004, event)
    row = replace(row, ref_pos_nwu_m=np.array(values[:3]), mass_kg=values[3])
    (cells,) = list(csv.reader(io.StringIO(row.line(), newline="")))
    assert cells == row.cells()


def test_a_lock_step_log_is_stamped_in_vehicle_time(tmp_path):
    log = FlightLog(tmp_path / "flight", sim_time=True)
    pkt = _packets()[0]
    log.vehicle_time(3.0)
    log.packet(pkt, wall_s=1000.0, now_s=0.0)
    log.vehicle_time(25.5)  # 22.5 s of flight, flown in 9 s of wall time
    log.packet(pkt, wall_s=1009.0, now_s=9.0)
    log.vehicle_time(25.0)  # an older state never moves the stamps back
    log.packet(pkt, wall_s=1009.5, now_s=9.5)
    log.close()
    stamps = [usec / 1e6 for usec, _ in read_tlog(tmp_path / "flight.tlog")]
    assert stamps[0] == pytest.approx(1000.0, abs=1e-5)
    assert stamps[1] - stamps[0] == pytest.approx(22.5, abs=1e-5)
    assert stamps[2] == stamps[1]


def test_a_real_time_log_is_stamped_by_the_wall_clock(tmp_path):
    log = FlightLog(tmp_path / "flight")
    log.vehicle_time(3.0)
    log.packet(_packets()[0], wall_s=1000.0, now_s=0.0)
    log.vehicle_time(25.5)
    log.packet(_packets()[0], wall_s=1009.0, now_s=9.0)
    log.close()
    stamps = [usec / 1e6 for usec, _ in read_tlog(tmp_path / "flight.tlog")]
    assert stamps[1] - stamps[0] == pytest.approx(9.0, abs=1e-5)

"""companion.runtime.record: a flight's messages, failsafe events and log rows, written to a
real flight log and read back."""

import io

import numpy as np

from companion.control import ControlOutput, ParameterEstimate
from companion.flightlog import FlightLog, read_table
from companion.runtime.phase import Phase
from companion.runtime.record import FlightRecord
from companion.runtime.report import FlightReport
from companion.state import VehicleState
from companion.trajectory import FigureEight


def _tick_row(record: FlightRecord, t_s: float, phase: Phase) -> None:
    z3 = np.zeros(3)
    state = VehicleState(t_s, np.array([0.1, 0.2, 1.5]), z3, z3, z3)
    out = ControlOutput(
        t_s=t_s,
        torque_flu_n_m=z3,
        thrust_n=6.9,
        motor_thrust_n=np.full(4, 1.7),
        saturated=np.zeros(4, dtype=bool),
        attitude_target_nwu_flu=np.array([1.0, 0.0, 0.0, 0.0]),
        rate_target_flu_rad_s=z3,
    )
    est = ParameterEstimate(0.7, np.diag([0.0123, 0.0135, 0.0227]), np.eye(7))
    record.row(state, FigureEight().sample(t_s), out, [0.4] * 4, 0.47, est, phase, 10.0 + t_s)


def test_a_failsafe_event_goes_to_the_report_stderr_the_vehicle_and_the_next_log_row(tmp_path):
    report, err, sent = FlightReport(), io.StringIO(), []
    log = FlightLog(tmp_path / "flight")
    record = FlightRecord(report, log, err, sent.append)
    _tick_row(record, 1.0, Phase.TRAJECTORY)
    record.event(1.002, "stale telemetry", "no state for 1.0 s", "landing")
    _tick_row(record, 1.004, Phase.LANDING)
    _tick_row(record, 1.008, Phase.LANDING)
    log.close()
    [event] = report.failsafes
    assert (event.t_s, event.kind, event.detail, event.action) == (
        1.002, "stale telemetry", "no state for 1.0 s", "landing"
    )  # fmt: skip
    assert err.getvalue() == "companion: FAILSAFE stale telemetry: no state for 1.0 s -> landing\n"
    assert sent == ["companion stale telemetry: landing"]
    rows = read_table(tmp_path / "flight.csv")
    assert [(r["phase"], r["event"]) for r in rows] == [
        ("trajectory", ""), ("landing", "stale telemetry: landing"), ("landing", "")
    ]  # fmt: skip


def test_a_noted_event_is_reported_and_logged_but_not_announced(tmp_path):
    report, err, sent = FlightReport(), io.StringIO(), []
    record = FlightRecord(report, None, err, sent.append)
    record.note(None, "interrupted", "signal", "land and disarm")
    _tick_row(record, 0.5, Phase.TAKEOFF)  # no log: nothing written, the event waits
    assert [e.t_s for e in report.failsafes] == [None]
    assert record.pending_event == "interrupted: land and disarm"
    assert err.getvalue() == "" and sent == []
    record.say("landing")
    assert err.getvalue() == "companion: landing\n"

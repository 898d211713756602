"""The identification on the ground station: the pure message builder, the SITL's forwarding,
and an independent client receiving the estimate during a real lock-step flight."""

from __future__ import annotations

import io
import math
import os
import threading
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.controllers import make_controller
from companion.gcs_stream import (
    CONVERGED_RELATIVE_STD,
    NAME_MAX_CHARS,
    NAMES,
    NO_STD,
    REJECTED_TEXT_EVERY_S,
    STATUSTEXT_MAX_CHARS,
    EventWatch,
    IdentifierReport,
    StreamSchedule,
    identifier_report,
    named_values,
)
from companion.vehicle import default_nominal_path, default_truth_path, load_vehicle
from sitl.server import MavlinkServer, ServerConfig, Simulation, parse_endpoint

mavlink = mavutil.mavlink
INERTIA = np.array(
    [[0.0123, -0.0012, -0.0001], [-0.0012, 0.0135, -0.0002], [-0.0001, -0.0002, 0.0227]]
)
MIN_RATE_HZ = 2.0


def _report(std=(math.inf,) * 7, healthy=True, rejected=0, reason="") -> IdentifierReport:
    return IdentifierReport(0.7, INERTIA, std, healthy, 3, rejected, reason)


def test_named_values_carry_the_estimate_its_confidence_and_health_in_order():
    std = (0.01, 0.5, 0.6, 0.012, 0.7, 0.015, 0.004)
    values = dict(named_values(_report(std)))
    assert list(values) == list(NAMES)
    assert all(len(name) <= NAME_MAX_CHARS for name in NAMES)
    assert values["id_mass"] == pytest.approx(0.7)
    assert values["id_Ixx"] == pytest.approx(0.0123) and values["id_Izz"] == pytest.approx(0.0227)
    assert values["id_Ixy"] == pytest.approx(-0.0012) and values["id_Iyz"] == pytest.approx(-0.0002)
    assert values["id_sd_M"] == pytest.approx(0.004) and values["id_sd_Iy"] == pytest.approx(0.012)
    assert values["id_sd_Ixy"] == pytest.approx(0.5)
    assert values["id_health"] == 1.0 and values["id_iter"] == 3.0


def test_an_unknown_deviation_is_sent_as_minus_one():
    values = dict(named_values(_report()))
    assert values["id_sd_M"] == NO_STD and values["id_sd_Ix"] == NO_STD


def test_events_say_converged_once_then_rejections_then_frozen():
    watch = EventWatch()
    assert watch.texts(_report(), 0.0) == []
    good = (CONVERGED_RELATIVE_STD / 2,) * 7
    first = watch.texts(_report(good), 0.2)
    assert len(first) == 1 and first[0].startswith("id converged: mass 0.700 kg")
    assert watch.texts(_report(good), 0.4) == []
    assert watch.texts(_report(good, rejected=1), 0.6) == ["id rejected an update (1 so far)"]
    assert watch.texts(_report(good, rejected=1), 0.8) == []
    # more rejections: said again, but not more often than every REJECTED_TEXT_EVERY_S
    assert watch.texts(_report(good, rejected=2), 1.0) == []
    later = 0.6 + REJECTED_TEXT_EVERY_S
    assert watch.texts(_report(good, rejected=3), later) == ["id rejected an update (3 so far)"]
    frozen = watch.texts(_report(good, healthy=False, rejected=3, reason="x" * 80), later)
    assert frozen[0].startswith("id frozen: x") and len(frozen[0]) == STATUSTEXT_MAX_CHARS
    assert watch.texts(_report(good, healthy=False, rejected=3), later + 0.2) == []


@given(st.lists(st.floats(0.0, 0.05), min_size=1, max_size=200))
def test_schedule_is_due_once_per_period_of_vehicle_time(steps):
    schedule = StreamSchedule(0.2)
    t = 0.0
    due = []
    for dt in steps:
        t += dt
        if schedule.due(t):
            due.append(t)
    assert due and due[0] == steps[0]
    # on a 0.2 s grid from the first report: never ahead of it, at most one step behind
    for k, t_k in enumerate(due):
        assert due[0] + 0.2 * k - 1e-9 <= t_k <= due[0] + 0.2 * k + 0.05 + 1e-9


def _server(endpoints: list[str], lockstep: bool) -> MavlinkServer:
    sim = Simulation(load_vehicle(default_truth_path()), seed=1)
    config = ServerConfig(endpoints=tuple(parse_endpoint(e) for e in endpoints), lockstep=lockstep)
    server = MavlinkServer(sim, config, log=io.StringIO())
    server.open()
    return server


def _listen() -> tuple[mavutil.mavfile, int]:
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    return conn, conn.port.getsockname()[1]


def test_sitl_forwards_companion_reports_to_its_other_endpoints_but_not_back():
    gcs, gcs_port = _listen()
    server = _server(["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{gcs_port}"], lockstep=False)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    companion = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{server.endpoints[0].local_address[1]}",
        source_system=1,
        source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
    )
    try:
        companion.mav.named_value_float_send(1234, b"id_mass", 0.7)
        companion.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"id converged")
        got = {}
        end = time.monotonic() + 5.0
        while len(got) < 2 and time.monotonic() < end:
            msg = gcs.recv_match(
                type=["NAMED_VALUE_FLOAT", "STATUSTEXT"], blocking=True, timeout=0.5
            )
            if msg is not None and msg.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER:
                got[msg.get_type()] = msg
        back = companion.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.3)
    finally:
        server.stop()
        thread.join(5.0)
        server.close()
        companion.close()
        gcs.close()
    assert got["NAMED_VALUE_FLOAT"].name == "id_mass" and got[
        "NAMED_VALUE_FLOAT"
    ].value == pytest.approx(0.7)
    assert got["NAMED_VALUE_FLOAT"].time_boot_ms == 1234
    assert got["STATUSTEXT"].text == "id converged"
    assert back is None  # not echoed to the endpoint it came from
    assert server.stats.forwarded == 2


@pytest.mark.slow
def test_an_independent_client_receives_the_identification_during_a_flight():
    """Lock-step SITL in a thread with two endpoints: the companion's, and a ground station's
    that only listens. The ground station sees id_* at >= 2 Hz of vehicle time while the
    companion flies, and the convergence STATUSTEXT."""

    from companion.fly_cli import flight_options, fly
    from companion.link import Link

    gcs, gcs_port = _listen()
    link = Link("udpin:127.0.0.1:0")
    server = _server(
        [f"udpout:127.0.0.1:{link.local_port}", f"udpout:127.0.0.1:{gcs_port}"], lockstep=True
    )
    thread = threading.Thread(target=server.run, daemon=True)
    received: list[tuple[float, float]] = []
    texts: list[str] = []
    done = threading.Event()

    def ground_station() -> None:
        while not done.is_set():
            msg = gcs.recv_match(
                type=["NAMED_VALUE_FLOAT", "STATUSTEXT"], blocking=True, timeout=0.2
            )
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.name == "id_mass":
                received.append((msg.time_boot_ms / 1000.0, msg.value))

    listener = threading.Thread(target=ground_station, daemon=True)
    thread.start()
    listener.start()
    args = flight_options(
        connect="", baud=57600, controller="inverse-dynamics", adaptive=True, output="motors",
        nominal=str(default_nominal_path()), param_error=0.3, duration=9.0, size=3.0,
        period=8.0, altitude=1.5, control_rate=250.0, lockstep=True, wait=10.0,
        stale_timeout=2.0, log=None, json=True,
    )  # fmt: skip
    try:
        code, result = fly(args, link=link)
    finally:
        done.set()
        listener.join(2.0)
        server.stop()
        thread.join(5.0)
        server.close()
        gcs.close()
    assert code == 0, result["outcome"]
    times = [t for t, _ in received]
    span_s = times[-1] - times[0]
    rate_hz = (len(times) - 1) / span_s
    assert span_s > 0.5 * result["sim_s"]
    assert rate_hz >= MIN_RATE_HZ, rate_hz
    # the estimate moves from the 30 % heavy belief towards the true 0.7 kg
    assert received[-1][1] == pytest.approx(0.7, rel=0.02)
    assert any(t.startswith("id converged") for t in texts), texts


def test_an_identifier_report_is_the_identifiers_estimate_confidence_and_health():
    ident = make_controller("inverse-dynamics", load_vehicle(default_nominal_path()), True)
    ident = ident.identifier
    report = identifier_report(ident)
    est = ident.estimate()
    assert report.mass_kg == est.mass_kg
    assert np.array_equal(report.inertia_kg_m2, est.inertia_kg_m2)
    assert report.relative_std == ident.relative_std().tolist() and len(report.relative_std) == 7
    assert (report.healthy, report.iterations, report.rejected) == (True, 0, 0)

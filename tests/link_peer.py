"""Helpers for the link's tests: a link to the loopback peer of conftest.py, a vehicle's
heartbeat from it, a hand-moved clock."""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from companion.link import Link

mavlink = mavutil.mavlink


class FakeClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def link_to(peer, **kwargs) -> Link:
    """A link sending to ``peer``'s port."""
    port = peer.port.getsockname()[1]
    return Link(f"udpout:127.0.0.1:{port}", **kwargs)


def recv_type(conn, mtype, timeout=2.0):
    """The next ``mtype`` message ``conn`` receives (failing the test without one)."""
    msg = conn.recv_match(type=mtype, blocking=True, timeout=timeout)
    assert msg is not None, f"no {mtype}"
    return msg


def vehicle_heartbeat(conn, custom_mode=0, base_mode=0):
    """A PX4 quadrotor's heartbeat from ``conn``."""
    conn.mav.heartbeat_send(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base_mode, custom_mode, 3
    )


def connected(peer, **kwargs) -> Link:
    """A link to ``peer`` that has found it as the vehicle."""
    link = link_to(peer, **kwargs)
    link.send_heartbeat()
    recv_type(peer, "HEARTBEAT")
    vehicle_heartbeat(peer)
    link.wait_vehicle(2.0)
    return link

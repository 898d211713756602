"""companion.runtime.setpoints: the setpoints on the wire, over a real loopback link."""

from __future__ import annotations

import numpy as np
import pytest

from companion.control import ControlOutput
from companion.follow_monitor import FollowMonitor
from companion.link import Link, mavlink
from companion.runtime.config import FlightConfig
from companion.runtime.setpoints import NO_MOTOR_COMMANDS, SetpointSender
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


class StepClock:
    """A wall clock that moves 1 ms per reading."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.001
        return self.t


def _recv(conn, mtype):
    msg = conn.recv_match(type=mtype, blocking=True, timeout=2.0)
    assert msg is not None, f"no {mtype}"
    return msg


def _sender(peer, output: str) -> tuple[SetpointSender, Link]:
    link = Link(f"udpout:127.0.0.1:{peer.port.getsockname()[1]}")
    link.send_heartbeat()
    _recv(peer, "HEARTBEAT")
    peer.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
    link.wait_vehicle(2.0)
    config = FlightConfig(output=output, lockstep=True)
    return SetpointSender(link, NOMINAL, config, FollowMonitor(), StepClock()), link


def _output(thrust_n: float) -> ControlOutput:
    return ControlOutput(
        t_s=1.5,
        torque_flu_n_m=np.zeros(3),
        thrust_n=thrust_n,
        motor_thrust_n=np.full(4, thrust_n / 4),
        saturated=np.zeros(4, dtype=bool),
        attitude_target_nwu_flu=np.array([1.0, 0.0, 0.0, 0.0]),
        rate_target_flu_rad_s=np.zeros(3),
    )


def test_a_motor_output_goes_out_as_hil_actuator_controls_and_is_held(peer):
    sender, link = _sender(peer, "motors")
    out = _output(NOMINAL.mass_kg * NOMINAL.gravity_m_s2)
    cmds, thrust_norm = sender.output(out)
    assert len(cmds) == 4 and all(0.0 < c < 1.0 for c in cmds)
    assert thrust_norm == pytest.approx(sender.hover_thrust_norm)
    msg = _recv(peer, "HIL_ACTUATOR_CONTROLS")
    assert msg.time_usec == 1_500_000
    np.testing.assert_allclose(msg.controls[:4], cmds, rtol=1e-6)
    assert msg.flags == mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    assert sender.presend_wall_s < sender.last_wall_s
    sender.resend()  # the hold between ticks: the same frame again
    again = _recv(peer, "HIL_ACTUATOR_CONTROLS")
    np.testing.assert_array_equal(again.controls, msg.controls)
    link.close()


def test_the_motor_paths_level_hold_is_an_attitude_at_hover_thrust(peer):
    sender, link = _sender(peer, "motors")
    sender.level_hold(None)
    msg = _recv(peer, "SET_ATTITUDE_TARGET")
    assert msg.thrust == pytest.approx(sender.hover_thrust_norm, rel=1e-6)
    np.testing.assert_allclose(msg.q, [1.0, 0.0, 0.0, 0.0], atol=1e-7)
    link.close()


def test_an_attitude_output_goes_out_as_set_attitude_target(peer):
    sender, link = _sender(peer, "attitude")
    cmds, thrust_norm = sender.output(_output(2.0 * NOMINAL.mass_kg * NOMINAL.gravity_m_s2))
    assert cmds is NO_MOTOR_COMMANDS
    msg = _recv(peer, "SET_ATTITUDE_TARGET")
    assert msg.thrust == pytest.approx(thrust_norm, rel=1e-6) and 0.0 < thrust_norm <= 1.0
    sender.idle(None)
    idle = _recv(peer, "SET_ATTITUDE_TARGET")
    assert idle.thrust == 0.0
    link.close()

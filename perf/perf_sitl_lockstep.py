"""Benchmark: `sitl serve --lockstep` driven over loopback UDP by a client that answers at once.

Starts ``sitl serve --lockstep`` as a subprocess on a free loopback port (250 Hz control,
1 kHz physics, realistic sensor noise), asks for ATTITUDE and LOCAL_POSITION_NED at the
control rate, arms, switches to OFFBOARD and then, for N simulated seconds, answers every
fresh ATTITUDE + LOCAL_POSITION_NED pair with one HIL_ACTUATOR_CONTROLS frame (hover commands
with a small altitude correction). Prints the real-time factor against the target >= 10x.

    python perf/perf_sitl_lockstep.py [--seconds 20] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion.control import normalized_motor_commands
from companion.vehicle import default_truth_path, load_vehicle
from sitl.plant import Plant

TARGET_RTF = 10.0
SERVER_BUDGET_US = 150.0
"""Server CPU per lock-step period that leaves the companion its share of a 400 us period."""
CONTROL_RATE_HZ = 250.0
PHYSICS_RATE_HZ = 1000.0
READY_TIMEOUT_S = 30.0
REPLY_TIMEOUT_S = 2.0
ALTITUDE_TARGET_M = 1.0
ALTITUDE_GAIN_PER_M = 0.15
CLIMB_DAMPING_PER_M_S = 0.2
ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
ID_LOCAL_POSITION = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ID_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
_ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class BenchmarkError(RuntimeError):
    """The SITL did not start or stopped answering."""


def _frames(datagram: bytes) -> list[tuple[int, bytes]]:
    """(message id, frame) of each MAVLink 2 frame in a datagram, without decoding them."""
    out = []
    i = 0
    n = len(datagram)
    while i + 12 <= n and datagram[i] == mavlink.PROTOCOL_MARKER_V2:
        length = 12 + datagram[i + 1]
        if datagram[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
            length += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        msg_id = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
        out.append((msg_id, datagram[i : i + length]))
        i += length
    return out


def _start_sitl(seed: int) -> tuple[subprocess.Popen[str], int]:
    cmd = [
        sys.executable,
        "-m",
        "sitl.cli",
        "serve",
        "--lockstep",
        "--control-rate",
        str(CONTROL_RATE_HZ),
        "--physics-rate",
        str(PHYSICS_RATE_HZ),
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--seed",
        str(seed),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT_S)
    line = proc.stdout.readline() if ready else ""
    if not line.startswith("sitl: ready"):
        proc.kill()
        raise BenchmarkError(f"no ready line from sitl serve (got {line!r})")
    endpoint = line.split()[2]
    return proc, int(endpoint.rsplit(":", 1)[1])


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process (Linux /proc), None where unavailable."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Client:
    """A minimal, fast MAVLink client on a plain UDP socket."""

    def __init__(self, port: int, reply_timeout_s: float = REPLY_TIMEOUT_S) -> None:
        self.addr = ("127.0.0.1", port)
        self.reply_timeout_s = reply_timeout_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(reply_timeout_s)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def recv(self) -> bytes:
        try:
            return self.sock.recv(65535)
        except TimeoutError as exc:
            raise BenchmarkError("the SITL stopped answering") from exc

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
        deadline = time.monotonic() + self.reply_timeout_s
        while time.monotonic() < deadline:
            for msg_id, frame in _frames(self.recv()):
                if msg_id == ID_ACK:
                    ack = self.parser.decode(bytearray(frame))
                    if ack.command == command:
                        return int(ack.result)
        raise BenchmarkError(f"no COMMAND_ACK for {command}")


def hover_commands() -> list[float]:
    """The truth vehicle's normalised hover commands, one per motor."""
    vehicle = load_vehicle(default_truth_path())
    return normalized_motor_commands(vehicle, Plant(vehicle).hover_thrusts_n()).tolist()


def arm_offboard(client: Client, hover: list[float]) -> None:
    """Ask for the lock-step's telemetry at the control rate, arm and switch to OFFBOARD."""
    client.send(client.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0))
    interval_us = round(1e6 / CONTROL_RATE_HZ)
    for msg_id in (ID_ATTITUDE, ID_LOCAL_POSITION):
        if client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us) != 0:
            raise BenchmarkError("SET_MESSAGE_INTERVAL refused")
    frame = client.mav.hil_actuator_controls_encode(0, hover + [0.0] * 12, _ARMED_FLAG, 1)
    for _ in range(3):  # the offboard handshake needs a setpoint stream first
        client.send(frame)
        time.sleep(0.01)
    if client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        raise BenchmarkError("arming refused")
    if client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) != 0:
        raise BenchmarkError("OFFBOARD refused")


def answer_periods(client: Client, steps: int, hover: list[float]) -> tuple[float, float]:
    """Answer ``steps`` fresh ATTITUDE + LOCAL_POSITION_NED pairs with a hover setpoint each;
    returns (simulated seconds, final altitude m)."""
    z_ned = 0.0
    vz_ned = 0.0
    t_first_ms = t_last_ms = None
    controls = hover + [0.0] * 12
    # one message object, its controls list updated in place: no per-step allocation
    setpoint = client.mav.hil_actuator_controls_encode(0, controls, _ARMED_FLAG, 1)
    decode = client.parser.decode
    for _ in range(steps):
        # hover with a little altitude hold, so the flight stays a flight
        k = 1.0 + ALTITUDE_GAIN_PER_M * (ALTITUDE_TARGET_M + z_ned) + CLIMB_DAMPING_PER_M_S * vz_ned
        for i in range(4):
            controls[i] = min(max(hover[i] * k, 0.0), 1.0)
        client.send(setpoint)
        got_att = got_pos = False
        give_up = time.monotonic() + client.reply_timeout_s
        while not (got_att and got_pos):
            if time.monotonic() > give_up:
                raise BenchmarkError("no fresh ATTITUDE + LOCAL_POSITION_NED pair")
            for msg_id, frame in _frames(client.recv()):
                if msg_id == ID_LOCAL_POSITION:
                    pos = decode(bytearray(frame))
                    z_ned, vz_ned = pos.z, pos.vz
                    t_last_ms = pos.time_boot_ms
                    if t_first_ms is None:
                        t_first_ms = pos.time_boot_ms
                    got_pos = True
                elif msg_id == ID_ATTITUDE:
                    got_att = True
    assert t_first_ms is not None and t_last_ms is not None
    return (t_last_ms - t_first_ms) / 1000.0 + 1.0 / CONTROL_RATE_HZ, -z_ned


def run(seconds: float, seed: int) -> float:
    """Fly ``seconds`` of simulated time in lock-step; returns the real-time factor."""
    hover = hover_commands()
    proc, port = _start_sitl(seed)
    try:
        client = Client(port)
        arm_offboard(client, hover)
        steps = round(seconds * CONTROL_RATE_HZ)
        server_cpu0 = _cpu_s(proc.pid)
        client_cpu0 = time.process_time()
        wall0 = time.perf_counter()
        sim_s, altitude_m = answer_periods(client, steps, hover)
        wall = time.perf_counter() - wall0
        client_cpu = time.process_time() - client_cpu0
        server_cpu1 = _cpu_s(proc.pid)
        print(f"steps: {steps}, simulated {sim_s:.2f} s in {wall:.3f} s wall")
        print(f"per control period: {wall / steps * 1e6:.0f} us (client + server, round trip)")
        if server_cpu0 is not None and server_cpu1 is not None:
            server_us = (server_cpu1 - server_cpu0) / steps * 1e6
            verdict = "within budget" if server_us <= SERVER_BUDGET_US else "over budget"
            print(
                f"server CPU per period: {server_us:.0f} us (budget <= {SERVER_BUDGET_US:g} us, "
                f"so that companion fly can reach {TARGET_RTF:g}x) {verdict}"
            )
        print(f"client CPU per period: {client_cpu / steps * 1e6:.0f} us")
        print(f"final altitude: {altitude_m:.2f} m (target {ALTITUDE_TARGET_M} m)")
        return sim_s / wall
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures with PASS/FAIL."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--smoke", action="store_true", help="about 1 simulated second")
    args = parser.parse_args(argv)
    seconds = 1.0 if args.smoke else args.seconds
    rtf = run(seconds, args.seed)
    verdict = "PASS" if rtf >= TARGET_RTF else "FAIL"
    print(
        f"sitl serve --lockstep over UDP, {CONTROL_RATE_HZ:g} Hz control, "
        f"{PHYSICS_RATE_HZ:g} Hz physics: {rtf:.1f}x real time (target >= {TARGET_RTF:g}x) {verdict}"
    )
    return 0 if (verdict == "PASS" or args.smoke) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The fuzzer's packets are what they say, and a short hypothesis campaign against the server
over real loopback UDP: no packet crashes it, and with trust set none moves the vehicle."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from test_server import Client, serving
from waiting import wait_for

from companion.wire import split_frames
from sitl import fc as fcm
from sitl import fuzz

mavlink = mavutil.mavlink
UNTRUSTED = tuple(range(2, 255))
"""Source ids of a third party when only 255 (the test client) is trusted."""
PACKETS_PER_EXAMPLE = 20
ANSWER_WAIT_S = 10.0
"""Generous: on a loaded machine the server may still be working through the campaign."""
ACK_ID = mavlink.MAVLINK_MSG_ID_COMMAND_ACK.to_bytes(3, "little")


BYTES_PER_EXAMPLE = 4096
"""Entropy of one example: enough for about twenty packets."""


def _decoded(frame: bytes) -> object:
    return mavlink.MAVLink(None).decode(bytearray(frame))


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=64, max_size=512))
def test_each_kind_of_packet_is_what_it_claims(data):
    mav = mavlink.MAVLink(None)
    kind, packet = fuzz.fuzz_packet(fuzz.ByteChoices(data), mav, (7,))
    assert kind in fuzz.PACKET_KINDS and packet
    if kind in ("valid", "mavlink1", "forged_signature"):
        msg = _decoded(packet)
        assert msg.get_type() in fuzz.FUZZED_MESSAGES and msg.get_srcSystem() == 7
        assert (packet[0] == mavlink.PROTOCOL_MARKER_V1) == (kind == "mavlink1")
        if kind != "mavlink1":
            signed = bool(packet[2] & mavlink.MAVLINK_IFLAG_SIGNED)
            assert signed == (kind == "forged_signature")
    elif kind == "truncated":
        with pytest.raises(mavlink.MAVError):
            _decoded(packet)
    elif kind == "bad_crc":
        # caught by the CRC, or (a changed message id) no longer a message anyone knows
        try:
            msg = _decoded(packet)
        except mavlink.MAVError:
            return
        assert isinstance(msg, mavlink.MAVLink_unknown)


def test_the_seeded_generator_repeats_for_a_seed_and_covers_every_kind_and_message():
    def run(seed: int) -> list[tuple[str, bytes]]:
        choices = fuzz.RngChoices(np.random.default_rng(seed))
        mav = mavlink.MAVLink(None)
        return [fuzz.fuzz_packet(choices, mav, UNTRUSTED) for _ in range(1500)]

    first = run(11)
    assert first == run(11) and first != run(12)
    assert {kind for kind, _ in first} == set(fuzz.PACKET_KINDS)
    names = {_decoded(p).get_type() for kind, p in first if kind == "valid"}
    assert names == set(fuzz.FUZZED_MESSAGES)


def _campaign(port: int, sources: tuple[int, ...], examples: int) -> None:
    blaster = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None)

    @settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.large_base_example,
        ],
    )
    @given(st.binary(min_size=BYTES_PER_EXAMPLE // 4, max_size=BYTES_PER_EXAMPLE))
    def blast(data):
        choices = fuzz.ByteChoices(data)
        for _ in range(PACKETS_PER_EXAMPLE):
            _, packet = fuzz.fuzz_packet(choices, mav, sources, fuzz.SITL_MESSAGES)
            blaster.sendto(packet, ("127.0.0.1", port))
        time.sleep(0.001)  # let the server's socket buffer drain between examples

    try:
        blast()
    finally:
        blaster.close()


def _answers_a_command(port: int) -> bool:
    """A fresh socket's REQUEST_MESSAGE gets its COMMAND_ACK (read raw: the fuzzed message
    intervals may have turned every stream up to 1 kHz, more than pymavlink parses)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    request = mav.command_long_encode(
        1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
    )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.2)
        sock.sendto(request.pack(mav), ("127.0.0.1", port))
        end = time.monotonic() + ANSWER_WAIT_S
        while time.monotonic() < end:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            frames, _ = split_frames(data)
            if any(f[0] == mavlink.PROTOCOL_MARKER_V2 and f[7:10] == ACK_ID for f in frames):
                return True
    return False


def test_fuzzed_input_from_any_system_never_crashes_the_server():
    # no --trust-sysid: every valid frame reaches its handler, commands and parameters too
    with serving(airborne=True) as (server, port):
        _campaign(port, (1, 42, 255), examples=60)
        assert _answers_a_command(port)
        stats = server.stats
        assert stats.handler_errors == 0
        assert stats.bad_frames > 0 and stats.messages > 0 and stats.setpoints > 0


def test_fuzzed_input_from_untrusted_systems_leaves_the_vehicle_holding():
    with serving(airborne=True, trusted=frozenset({255})) as (server, port):
        client = Client(port)
        try:
            _campaign(port, UNTRUSTED, examples=60)
            assert wait_for(lambda: server.stats.untrusted > 500)
            hb = client.wait("HEARTBEAT", 3.0)
            assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.custom_mode == fcm.HOLD.custom_mode
            assert client.param("COM_OF_LOSS_T") == pytest.approx(1.0)
            assert server.stats.setpoints == 0 and server.stats.handler_errors == 0
        finally:
            client.close()

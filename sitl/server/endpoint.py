"""The server's UDP endpoints: where it speaks MAVLink, to whom, and at which rates.

An :class:`Endpoint` is one socket with its own MAVLink sequence, peers and telemetry
streams; it frames what it sends (pymavlink messages, or :mod:`companion.wire` frames for the
hot telemetry) and counts send errors instead of raising them.
"""

from __future__ import annotations

import math
import os
import socket
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion import wire
from sitl.errors import ServerError

SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
BATCH_BYTES = 1200
"""Telemetry due at one tick shares datagrams up to this size (PX4 also packs its UDP sends)."""
ENDPOINT_KINDS = ("udpin", "udpout")
MAX_UDP_PARTNERS = 4
"""A udpin endpoint answers at most this many peers at once."""
PARTNER_TIMEOUT_S = 10.0
"""A udpin partner silent for this long (wall seconds) gives its place up (a restarted client
on a new port can join again)."""


@dataclass(frozen=True)
class EndpointSpec:
    """``udpin:HOST:PORT`` (listen, answer the peers that sent valid frames) or
    ``udpout:HOST:PORT`` (push)."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> EndpointSpec:
    """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``; :class:`ServerError` says what is wrong."""
    parts = str(text).split(":")
    if len(parts) != 3 or parts[0] not in ENDPOINT_KINDS:
        raise ServerError(f"endpoint {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError as exc:
        raise ServerError(f"endpoint {text!r}: port {port_text!r} is not a number") from exc
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise ServerError(f"endpoint {text!r}: port out of range")
    if not host:
        raise ServerError(f"endpoint {text!r}: empty host")
    return EndpointSpec(kind, host, port)


class Stream:
    """One telemetry stream of an endpoint: its interval and when it is next due (us)."""

    __slots__ = ("interval_us", "next_due_us")

    def __init__(self, interval_us: int) -> None:
        self.interval_us = interval_us
        self.next_due_us = 0


Address = tuple[str, int]
"""A UDP peer: (host, port)."""

_SEQ_MASK = 0xFF
"""MAVLink sequence numbers wrap at 256."""


class Endpoint:
    """One UDP socket with its own MAVLink sequence, peers and telemetry rates.

    A udpout endpoint sends to its one fixed address. A udpin endpoint answers its partners:
    the first peers (at most :data:`MAX_UDP_PARTNERS`) whose frames passed every check
    (CRC, signature, trusted system id), each until it falls silent for
    :data:`PARTNER_TIMEOUT_S`. A packet from another address never takes their place; PX4
    likewise keeps the first partner address of a UDP link.
    """

    def __init__(self, spec: EndpointSpec, rates_hz: dict[int, float]) -> None:
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        # partner address -> wall time of its last valid frame (udpin only)
        self.partners: dict[Address, float] = {}
        self.remotes: list[Address] = []
        try:
            if spec.kind == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((spec.host, spec.port))
            else:
                self.sock.bind(("0.0.0.0", 0))
                self.remotes = [(socket.gethostbyname(spec.host), spec.port)]
        except OSError as exc:
            self.sock.close()
            raise ServerError(f"endpoint {spec}: {exc.strerror or exc}") from exc
        self.mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        # companion.wire's framing applies (MAVLink 2; signing is checked again per frame)
        self.fast_pack = wire.can_frame_fast(self.mav)
        self.parser = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        self.streams: dict[int, Stream] = {}
        for msg_id, hz in rates_hz.items():
            self.streams[msg_id] = Stream(round(1e6 / hz) if hz > 0 else 0)
        self.next_any_due_us = 0
        # the flight-controller cycle (tick) each motor-output stream last reported
        self.motor_sent_tick: dict[int, int] = {}
        self.active: list[tuple[int, Stream]] = []
        self.recompute_next_due()
        self.last_heartbeat_wall = -math.inf
        self.last_batch: list[bytes] = []
        """The datagrams of the last telemetry batch (a lock-step step's answer, sent again
        to a client that retransmits the setpoint it answered)."""
        self.sent = 0
        self.send_errors = 0

    @property
    def local_address(self) -> Address:
        """The bound (host, port) of the socket."""
        host, port = self.sock.getsockname()[:2]
        return host, port

    def describe(self) -> str:
        """``kind:host:port`` with the port actually bound."""
        if self.spec.kind == "udpin":
            host, port = self.local_address
            return f"udpin:{host}:{port}"
        return str(self.spec)

    def admit(self, addr: Address, now: float) -> bool:
        """Note a valid frame from ``addr``; True if ``addr`` is (now) answered here."""
        if self.spec.kind != "udpin":
            return True
        partners = self.partners
        if addr in partners:
            partners[addr] = now
            return True
        for old, seen in list(partners.items()):
            if now - seen > PARTNER_TIMEOUT_S:
                del partners[old]
        if len(partners) >= MAX_UDP_PARTNERS:
            self.remotes = list(partners)
            return False
        partners[addr] = now
        self.remotes = list(partners)
        return True

    def send(self, msg: mavlink.MAVLink_message) -> bool:
        if not self.remotes:
            return False
        packed = self.pack(msg)
        ok = False
        for remote in self.remotes:
            ok = self.send_to(packed, remote) or ok
        if ok:
            self.sent += 1
        return ok

    def reply(
        self, addr: Address, msg: mavlink.MAVLink_message | tuple[wire.FrameEncoder, bytes]
    ) -> bool:
        """``msg`` to the peer at ``addr`` only (an answer to what it asked)."""
        if self.send_to(self.pack(msg), addr):
            self.sent += 1
            return True
        return False

    def send_to(self, packed: bytes, remote: Address) -> bool:
        """One datagram to ``remote``; a send error is counted, not raised."""
        try:
            self.sock.sendto(packed, remote)
        except OSError:
            self.send_errors += 1
            return False
        return True

    def pack(self, msg: mavlink.MAVLink_message | tuple[wire.FrameEncoder, bytes]) -> bytes:
        """``msg`` framed with this endpoint's next sequence number (and signature)."""
        mav = self.mav
        # the hot telemetry comes as (encoder, payload) for companion.wire, the rest as
        # pymavlink messages; both are framed here so sequence numbers follow the order sent
        packed = msg[0].frame_payload(mav.seq, msg[1]) if type(msg) is tuple else msg.pack(mav)
        mav.seq = (mav.seq + 1) & _SEQ_MASK
        return packed

    def send_batch(
        self, msgs: list[mavlink.MAVLink_message | tuple[wire.FrameEncoder, bytes]]
    ) -> None:
        """Send several messages, packed into as few datagrams as :data:`BATCH_BYTES` allows."""
        datagrams: list[bytes] = []
        self.last_batch = datagrams
        if not self.remotes or not msgs:
            return
        buf = bytearray()
        for msg in msgs:
            packed = self.pack(msg)
            if buf and len(buf) + len(packed) > BATCH_BYTES:
                datagrams.append(bytes(buf))
                self.send_bytes(datagrams[-1])
                buf = bytearray()
            buf += packed
            self.sent += 1
        datagrams.append(bytes(buf))
        self.send_bytes(datagrams[-1])

    def send_bytes(self, data: bytes) -> None:
        """Send packed frames to every partner."""
        for remote in self.remotes:
            self.send_to(data, remote)

    def recompute_next_due(self) -> None:
        self.active = [(i, s) for i, s in self.streams.items() if s.interval_us > 0]
        self.next_any_due_us = min((s.next_due_us for _, s in self.active), default=1 << 62)

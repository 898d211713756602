"""When each datagram arrived: the kernel's receive stamp, on the monotonic clock.

A real-time server that wakes late (a busy machine) finds datagrams from several endpoints
waiting. PX4's receiver threads publish each message as it arrives, so a controller cycle
sees every setpoint that arrived before it ran, in arrival order, whatever the socket. To take
them so, the server needs their arrival times, not the time it read them: Linux stamps each
datagram on arrival (SO_TIMESTAMPNS) when asked. Elsewhere, or if the socket refuses, the
read time stands in (the order of reading, as before).
"""

from __future__ import annotations

import platform
import socket
import struct
import sys
import time

from sitl.server.endpoint import Address, Endpoint
from sitl.server.reporter import Reporter

LINUX_SO_TIMESTAMPNS = 35
"""SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) in Linux's generic socket options (x86, arm, riscv);
Python's socket module does not name it."""
_OTHER_OPTION_NUMBERS = ("alpha", "mips", "parisc", "ppc", "powerpc", "sparc")
"""Linux architectures whose socket options are numbered apart: there 35 is another option."""
_TIMESPEC = struct.Struct("@ll")
"""The struct timespec SO_TIMESTAMPNS delivers: seconds, nanoseconds (CLOCK_REALTIME), each
a C long (8 bytes on a 64-bit Linux, 4 on a 32-bit one, whose kernels send the 32-bit
layout for this option)."""
ANCILLARY_BYTES = socket.CMSG_SPACE(_TIMESPEC.size)
NS_PER_S = 1e9
MAX_DATAGRAM = 65535
Arrival = tuple[float, int, Endpoint, bytes, Address]
"""A datagram waiting: arrival time (monotonic s), order of reading, endpoint, bytes, sender."""


def enable(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram ``sock`` receives; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    if platform.machine().lower().startswith(_OTHER_OPTION_NUMBERS):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, LINUX_SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive(sock: socket.socket, max_bytes: int) -> tuple[bytes, tuple, float]:
    """One datagram from ``sock`` (non-blocking: BlockingIOError when none): its bytes, the
    sender's address and when it arrived, on the :func:`time.monotonic` clock (the read time
    when the kernel gave no stamp)."""
    data, ancillary, _flags, addr = sock.recvmsg(max_bytes, ANCILLARY_BYTES)
    now = time.monotonic()
    for level, kind, raw in ancillary:
        if (
            level == socket.SOL_SOCKET
            and kind == LINUX_SO_TIMESTAMPNS
            and len(raw) >= _TIMESPEC.size
        ):
            sec, nsec = _TIMESPEC.unpack_from(raw)
            # the stamp is on the wall clock: moved to the monotonic one by their offset now
            arrived = sec + nsec / NS_PER_S - (time.time() - now)
            return data, addr, min(arrived, now)
    return data, addr, now


def waiting(endpoints: list[Endpoint], reporter: Reporter) -> list[Arrival]:
    """Every datagram waiting at any of ``endpoints``, with its arrival time, oldest first (a
    receive error ends that endpoint's reading, logged)."""
    out: list[Arrival] = []
    for ep in endpoints:
        while True:
            try:
                data, addr, arrived = receive(ep.sock, MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                reporter.log("recv", f"{ep.describe()}: receive error: {exc}")
                break
            out.append((arrived, len(out), ep, data, addr[:2]))
    out.sort()
    return out

"""What the benchmarks that start `sitl serve` and `companion fly` share: a free UDP port."""

from __future__ import annotations

import socket


def free_udp_port() -> int:
    """A loopback UDP port free right now (the process it is given to binds it just after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])

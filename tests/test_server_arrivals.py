"""sitl.server.arrivals: the kernel's arrival stamp of each datagram, on real loopback UDP."""

import select
import socket
import sys
import time

import pytest

from sitl.server import arrivals


def _pair() -> tuple[socket.socket, socket.socket]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx


@pytest.mark.parametrize("stamped", [True, False])
def test_a_datagram_is_stamped_when_it_arrived_not_when_it_was_read(stamped):
    rx, tx = _pair()
    try:
        if stamped:
            assert arrivals.enable(rx) == sys.platform.startswith("linux")
        before = time.monotonic()
        tx.sendto(b"one", rx.getsockname())
        assert select.select([rx], [], [], 5.0)[0]
        seen = time.monotonic()
        data, addr, arrived = arrivals.receive(rx, 100)
        assert data == b"one" and addr[0] == "127.0.0.1"
        if stamped and sys.platform.startswith("linux"):
            # the clocks' offset is read a second time: a few microseconds of slack
            assert before - 1e-3 <= arrived <= seen
        else:
            assert arrived >= seen  # the read time stands in
        with pytest.raises(BlockingIOError):
            arrivals.receive(rx, 100)
    finally:
        rx.close()
        tx.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel stamps: Linux")
def test_two_sockets_read_out_of_order_give_the_order_of_arrival():
    first, tx = _pair()
    second, _ = _pair()
    try:
        for sock in (first, second):
            arrivals.enable(sock)
        tx.sendto(b"a", second.getsockname())
        assert select.select([second], [], [], 5.0)[0]
        tx.sendto(b"b", first.getsockname())
        assert select.select([first], [], [], 5.0)[0]
        b = arrivals.receive(first, 10)  # read first, arrived last
        a = arrivals.receive(second, 10)
        assert a[2] <= b[2] and (a[0], b[0]) == (b"a", b"b")
    finally:
        for sock in (first, second, tx):
            sock.close()

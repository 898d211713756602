"""The companion's ``--connect`` URL: checked before anything is opened, and explained.

Pure: text in, text out. pymavlink accepts ``udpin:HOST:PORT``, ``udpout:HOST:PORT``,
``tcp:HOST:PORT`` and serial devices; it reports a bad port as an OverflowError traceback or,
for ``udpout`` port 0, not at all (the heartbeats go nowhere). These checks say it in one line.
"""

from __future__ import annotations

from companion.errors import CompanionError

PORT_MAX = 65535
LISTENING_KINDS = ("udpin", "udp", "tcpin")
SENDING_KINDS = ("udpout", "udpbcast", "tcp")
NETWORK_KINDS = LISTENING_KINDS + SENDING_KINDS


class ConnectUrlError(CompanionError, ValueError):
    """A ``--connect`` URL that cannot name a MAVLink link; the message quotes it."""


def check_connect_url(url: str) -> str:
    """``url`` unchanged when it is a network URL with a host and a usable port, or anything
    else (a serial device, checked when opened); :class:`ConnectUrlError` otherwise."""
    if "://" in url:  # a web-style URL (udp://HOST:PORT is MAVSDK's), also for our kinds
        raise ConnectUrlError(
            f"{url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device"
        )
    kind, sep, rest = url.partition(":")
    if not sep or kind not in NETWORK_KINDS:
        return url
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ConnectUrlError(f"{url!r}: expected {kind}:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError as exc:
        raise ConnectUrlError(f"{url!r}: port {port_text!r} is not a number") from exc
    lowest = 1 if kind in SENDING_KINDS else 0
    if not lowest <= port <= PORT_MAX:
        raise ConnectUrlError(f"{url!r}: port {port} is outside {lowest}..{PORT_MAX}")
    return url


def waiting_text(url: str, wait_s: float) -> str:
    """What the companion waits for, on which address, and which side must send first."""
    kind, _, rest = url.partition(":")
    if kind in LISTENING_KINDS:
        return (
            f"waiting up to {wait_s:g} s for a vehicle heartbeat on {rest} ({kind}: listening, "
            f"the vehicle must send first, e.g. PX4 SITL's offboard port or "
            f"`sitl serve --mavlink udpout:{_loopback(rest)}`)"
        )
    if kind in SENDING_KINDS:
        return (
            f"waiting up to {wait_s:g} s for a vehicle heartbeat from {rest} ({kind}: sending "
            f"heartbeats there, the vehicle must listen, e.g. `sitl serve --mavlink udpin:{rest}`)"
        )
    return f"waiting up to {wait_s:g} s for a vehicle heartbeat on the serial device {url}"


def _loopback(host_port: str) -> str:
    host, _, port = host_port.rpartition(":")
    return f"127.0.0.1:{port}" if host in ("0.0.0.0", "") else host_port

"""sitl.server.endpoint: endpoint strings, udpin partners and stream rates, on real sockets."""

from __future__ import annotations

import pytest

from sitl.errors import ServerError
from sitl.server.endpoint import MAX_UDP_PARTNERS, PARTNER_TIMEOUT_S, Endpoint, parse_endpoint
from sitl.server.telemetry import DEFAULT_RATES_HZ


@pytest.mark.parametrize(
    "text",
    [
        "udp:1.2.3.4:5",
        "udpin:127.0.0.1",
        "udpin:127.0.0.1:notaport",
        "udpout:127.0.0.1:0",
        "tcp:x:1",
    ],
)
def test_bad_endpoints_are_refused_with_a_clear_error(text):
    with pytest.raises(ServerError, match="endpoint"):
        parse_endpoint(text)


def test_an_endpoint_string_round_trips():
    spec = parse_endpoint("udpout:127.0.0.1:14550")
    assert (spec.kind, spec.host, spec.port) == ("udpout", "127.0.0.1", 14550)
    assert parse_endpoint(str(spec)) == spec


def test_udpin_answers_its_first_partners_until_they_fall_silent():
    ep = Endpoint(parse_endpoint("udpin:127.0.0.1:0"), DEFAULT_RATES_HZ)
    try:
        peers = [("127.0.0.1", 40000 + i) for i in range(MAX_UDP_PARTNERS)]
        for peer in peers:
            assert ep.admit(peer, 0.0)
        newcomer = ("127.0.0.1", 50000)
        assert not ep.admit(newcomer, 1.0)
        assert ep.remotes == peers
        # the partners keep talking except the first, which falls silent
        for peer in peers[1:]:
            assert ep.admit(peer, PARTNER_TIMEOUT_S)
        assert ep.admit(newcomer, PARTNER_TIMEOUT_S + 0.5)
        assert newcomer in ep.remotes and peers[0] not in ep.remotes
    finally:
        ep.sock.close()


def test_streams_start_at_the_default_rates_and_describe_names_the_bound_port():
    ep = Endpoint(parse_endpoint("udpin:127.0.0.1:0"), DEFAULT_RATES_HZ)
    try:
        for msg_id, hz in DEFAULT_RATES_HZ.items():
            assert ep.streams[msg_id].interval_us == (round(1e6 / hz) if hz > 0 else 0)
        assert ep.describe() == f"udpin:127.0.0.1:{ep.local_address[1]}"
        assert ep.local_address[1] > 0
    finally:
        ep.sock.close()


def test_an_unresolvable_udpout_host_is_a_server_error_naming_the_endpoint():
    with pytest.raises(ServerError, match=r"endpoint udpout:no\.such\.host\.invalid:14550"):
        Endpoint(parse_endpoint("udpout:no.such.host.invalid:14550"), DEFAULT_RATES_HZ)

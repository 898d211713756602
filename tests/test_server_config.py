"""sitl.server.config: how the server runs, checked when it is built; the counters' report."""

from __future__ import annotations

import math

import pytest

from sitl.errors import ServerError
from sitl.server.config import ServerConfig, ServerStats
from sitl.server.endpoint import parse_endpoint

ENDPOINTS = (parse_endpoint("udpin:127.0.0.1:0"),)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"endpoints": ()}, "at least one --mavlink endpoint"),
        ({"trusted_sysids": frozenset({0})}, "trusted system id must be 1..255"),
        ({"speed": 0.0}, "speed must be finite and > 0"),
        ({"lockstep_rate_hz": math.nan}, "lockstep_rate_hz must be finite and > 0"),
        ({"lockstep_timeout_s": -1.0}, "lockstep_timeout_s must be finite and > 0"),
        ({"duration_s": math.inf}, "duration_s must be finite and > 0"),
    ],
)
def test_an_impossible_configuration_is_a_server_error(options, message):
    with pytest.raises(ServerError, match=message):
        ServerConfig(**{"endpoints": ENDPOINTS, **options})


def test_the_vehicles_own_system_id_may_be_trusted():
    assert ServerConfig(ENDPOINTS, trusted_sysids=frozenset({1, 255})).trusted_sysids == {1, 255}


def test_the_counters_report_every_field_and_the_signing_counts_by_kind():
    stats = ServerStats(datagrams=3, setpoints=2)
    report = stats.as_dict()
    assert report["datagrams"] == 3 and report["setpoints"] == 2
    assert report["signing"] == stats.signing.as_dict()
    assert set(report) == {name for name in vars(stats)}

"""companion.runtime.report: the flight report's pieces."""

from companion.follow_monitor import FollowMonitor
from companion.link import LinkStats
from companion.runtime.report import link_counters


def test_the_link_object_carries_the_counters_and_the_newest_twenty_statustexts():
    stats = LinkStats(received=9, sent=4, bad_packets=2, foreign=1, foreign_address=3)
    stats.command_resends = 5
    stats.statustexts = [f"text {i}" for i in range(25)]
    out = link_counters(stats, 7, FollowMonitor(), None)
    assert (out["received"], out["sent"], out["bad_packets"]) == (9, 4, 2)
    assert (out["foreign"], out["foreign_address"], out["command_resends"]) == (1, 3, 5)
    assert out["implausible_states"] == 7 and out["echoes_judged"] == 0
    assert out["statustext"] == [f"text {i}" for i in range(5, 25)]
    assert "signing" not in out

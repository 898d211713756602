"""sitl.server.reporter: log lines limited to one per kind per interval, on an injected clock."""

from __future__ import annotations

import io

from sitl.server.reporter import LOG_INTERVAL_S, Reporter


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_a_kind_logs_once_per_interval_and_then_says_how_many_it_suppressed():
    out, clock = io.StringIO(), _Clock()
    reporter = Reporter(out, clock)
    assert reporter.log("garbage", "first")
    assert not reporter.log("garbage", "second")
    assert not reporter.log("garbage", "third")
    assert reporter.log("other", "another kind is not limited by the first")
    clock.now_s += LOG_INTERVAL_S
    assert reporter.log("garbage", "fourth")
    assert out.getvalue().splitlines() == [
        "sitl: first",
        "sitl: another kind is not limited by the first",
        "sitl: fourth (2 similar suppressed)",
    ]


def test_unlimited_lines_always_go_out():
    out = io.StringIO()
    reporter = Reporter(out, _Clock())
    for _ in range(3):
        assert reporter.log("lockstep", "state change", limited=False)
    assert len(out.getvalue().splitlines()) == 3

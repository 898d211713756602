"""bench.windows: the sample buffer between the reader thread and the main thread, and the
measurement windows cut from it by board time or host time."""

from bench import protocol as p
from bench.windows import SampleWindows, TimedSample


class _Clock:
    """Host time that moves only when the test says (or by ``step_s`` per reading)."""

    def __init__(self, step_s: float = 0.0) -> None:
        self.t_s = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t_s += self.step_s
        return self.t_s


def _sample(t_ms: int) -> TimedSample:
    return TimedSample(host_s=t_ms / 1000.0, sample=p.Sample(t_ms, 1, 1500, (100, 200)))


def _windows(clock: _Clock, faults: list[str] | None = None) -> SampleWindows:
    def check() -> None:
        if faults:
            raise RuntimeError(faults[0])

    return SampleWindows(clock, beat=lambda: None, check=check)


def test_drain_hands_out_the_buffered_samples_once():
    w = _windows(_Clock())
    for t in (0, 10, 20):
        w.push(_sample(t))
    assert [ts.sample.t_ms for ts in w.drain()] == [0, 10, 20]
    assert w.drain() == []


def test_a_board_window_opens_at_its_first_sample_and_keeps_what_comes_after_it():
    w = _windows(_Clock())
    seen = []
    for t in range(0, 200, 10):  # 0..190 ms on the board
        w.push(_sample(t))
    out = w.collect_board(0.1, seen.append)
    # a new stream (no sample before the window): 100 ms of board time from its first one
    assert [ts.sample.t_ms for ts in out] == list(range(0, 100, 10))
    assert seen == out
    # the samples past the window wait for the next one
    assert [ts.sample.t_ms for ts in w.drain()] == list(range(100, 200, 10))


def test_a_board_window_waits_for_the_sample_that_closes_it():
    arriving = [_sample(t) for t in (10, 20, 30, 40, 50, 60)]
    w: SampleWindows

    def reader() -> None:  # one sample arrives each time the main thread looks
        if arriving:
            w.push(arriving.pop(0))

    w = SampleWindows(_Clock(), beat=reader, check=lambda: None)
    w.push(_sample(0))
    w.drain()  # the stream is known: the window runs 50 ms from its newest sample
    out = w.collect_board(0.05, None)
    assert [ts.sample.t_ms for ts in out] == [10, 20, 30, 40]
    # it returned on the sample at 50 ms (kept for the next window), not before, not later
    assert [ts.sample.t_ms for ts in arriving] == [60]
    assert [ts.sample.t_ms for ts in w.drain()] == [50]


def test_a_host_window_ends_on_the_host_clock():
    clock = _Clock(step_s=0.01)  # each reading of the clock is 10 ms later
    w = _windows(clock)
    w.push(_sample(0))
    w.push(_sample(10))
    out = w.collect_host(0.05, None)
    assert [ts.sample.t_ms for ts in out] == [0, 10]
    assert clock.t_s >= 0.05


def test_a_fault_raised_by_the_check_ends_the_wait():
    faults: list[str] = []
    w = _windows(_Clock(), faults)
    faults.append("watchdog")
    try:
        w.collect_board(1.0, None)
    except RuntimeError as exc:
        assert str(exc) == "watchdog"
    else:
        raise AssertionError("the fault did not end the window")

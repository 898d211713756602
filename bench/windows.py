"""The samples the client's reader thread receives, buffered for the main thread, and the
measurement windows cut from them: timed by the samples' board stamps or by the host's
clock (see :meth:`bench.client.BenchClient.collect`)."""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass

from bench import protocol as p

SAMPLE_BUFFER = 100000
SAMPLE_WAIT_S = 0.05
"""Longest wait for a sample before the main thread checks for faults again (host s)."""
MS_PER_S = 1000.0


@dataclass(frozen=True)
class TimedSample:
    """A sample with the host's monotonic receive time (s)."""

    host_s: float
    sample: p.Sample


class SampleWindows:
    """The buffer between the reader thread (:meth:`push`) and the main thread (:meth:`drain`,
    :meth:`collect_host`, :meth:`collect_board`). ``beat`` and ``check`` are the client's:
    the main thread shows progress and raises a fault while it waits."""

    def __init__(
        self,
        clock: Callable[[], float],
        beat: Callable[[], None],
        check: Callable[[], None],
    ) -> None:
        self._clock = clock
        self._beat = beat
        self._check = check
        self._samples: collections.deque[TimedSample] = collections.deque(maxlen=SAMPLE_BUFFER)
        self._sample_cv = threading.Condition()
        self._board_ms: int | None = None
        """The timestamp of the newest sample received (board ms)..."""
        self._board_recv_s = 0.0
        """...and when it was received (host s)."""

    def push(self, ts: TimedSample) -> None:
        """A sample the reader thread received."""
        with self._sample_cv:
            self._board_ms, self._board_recv_s = ts.sample.t_ms, ts.host_s
            self._samples.append(ts)
            self._sample_cv.notify_all()

    def restart(self) -> None:
        """A new stream: a window opens at its first sample."""
        with self._sample_cv:
            self._board_ms = None

    def wake(self) -> None:
        """Wake a waiting main thread (a fault)."""
        with self._sample_cv:
            self._sample_cv.notify_all()

    def drain(self) -> list[TimedSample]:
        """The buffered samples, which are forgotten."""
        with self._sample_cv:
            batch = list(self._samples)
            self._samples.clear()
        return batch

    def collect_host(
        self, duration_s: float, on_sample: Callable[[TimedSample], None] | None
    ) -> list[TimedSample]:
        """The buffered samples and those of the next ``duration_s`` host seconds."""
        out: list[TimedSample] = []
        end = self._clock() + duration_s
        while True:
            self._beat()
            self._check()
            with self._sample_cv:
                if not self._samples:
                    self._sample_cv.wait(min(SAMPLE_WAIT_S, max(0.0, end - self._clock())))
                batch = list(self._samples)
                self._samples.clear()
            _hand_out(batch, on_sample, out)
            self._check()
            if self._clock() >= end:
                return out

    def collect_board(
        self, duration_s: float, on_sample: Callable[[TimedSample], None] | None
    ) -> list[TimedSample]:
        """The buffered samples and those of the next ``duration_s`` board seconds (see
        :meth:`bench.client.BenchClient.collect`)."""
        out: list[TimedSample] = []
        with self._sample_cv:
            if self._board_ms is None:
                end_ms = None
            else:
                since_s = self._clock() - self._board_recv_s
                end_ms = self._board_ms + (since_s + duration_s) * MS_PER_S
        while True:
            self._beat()
            self._check()
            with self._sample_cv:
                if not self._samples:
                    self._sample_cv.wait(SAMPLE_WAIT_S)
                batch = list(self._samples)
                self._samples.clear()
                if batch and end_ms is None:  # no sample before the window: it opens now
                    end_ms = batch[0].sample.t_ms + duration_s * MS_PER_S
                cut = next(
                    (i for i, ts in enumerate(batch) if ts.sample.t_ms >= end_ms), len(batch)
                )
                self._samples.extendleft(reversed(batch[cut:]))
            _hand_out(batch[:cut], on_sample, out)
            self._check()
            if cut < len(batch):
                return out


def _hand_out(
    batch: list[TimedSample],
    on_sample: Callable[[TimedSample], None] | None,
    out: list[TimedSample],
) -> None:
    for ts in batch:
        if on_sample is not None:
            on_sample(ts)
        out.append(ts)

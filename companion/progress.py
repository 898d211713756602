"""The one progress bar of the three CLIs: tqdm on stderr, with the elapsed time and an ETA.

Every run longer than a few seconds (``sitl sweep``, ``sitl report``, ``bench sensor-cal``,
``bench sweep``, ``bench calibrate``) shows one; ``--quiet`` or ``--json`` turn it off, and it
never writes to stdout, which stays machine-readable. On a terminal the bar is redrawn in
place; into a log file it writes a whole line now and then instead.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

REDRAW_S = 0.2
"""Shortest time between redraws on a terminal."""
LOG_EVERY_S = 10.0
"""Shortest time between lines in a log file (stderr not a terminal)."""


class _Lines:
    """A stream for tqdm that turns its carriage-return redraws into whole lines."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self._last = ""

    def write(self, text: str) -> None:
        text = text.replace("\r", "").rstrip()
        if text and text != self._last:  # closing redraws the last state once more
            self._last = text
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()


def _isatty(stream: TextIO) -> bool:
    return bool(getattr(stream, "isatty", lambda: False)())


class Progress:
    """A progress bar over ``total`` items (the total may be set later, once known)."""

    def __init__(
        self,
        desc: str,
        total: int = 0,
        *,
        enabled: bool = True,
        unit: str = "it",
        stream: TextIO | None = None,
    ) -> None:
        stream = sys.stderr if stream is None else stream
        tty = _isatty(stream)
        self._bar = tqdm(
            total=total,
            desc=desc,
            unit=unit,
            file=stream if tty else _Lines(stream),
            disable=not enabled,
            mininterval=REDRAW_S if tty else LOG_EVERY_S,
            ascii=not tty,
            dynamic_ncols=tty,
            leave=True,
        )

    @property
    def total(self) -> int:
        """Items to do."""
        return int(self._bar.total or 0)

    @total.setter
    def total(self, value: int) -> None:
        self._bar.total = value
        self._bar.refresh()

    @property
    def done(self) -> int:
        """Items done so far."""
        return int(self._bar.n)

    def advance(self, n: int = 1, text: str = "") -> None:
        """``n`` more items done; ``text`` says what is being done now."""
        if text:
            self._bar.set_postfix_str(text, refresh=False)
        self._bar.update(n)

    def show(self, done: int, total: int, text: str = "") -> None:
        """The bench's form: ``done`` of ``total`` items so far."""
        if total != self.total:
            self.total = total
        self.advance(done - self.done, text)

    def callback(self) -> Callable[[int, int, str], None]:
        """:meth:`show` as the ``progress(done, total, text)`` callback the bench's loops take."""
        return self.show

    def close(self) -> None:
        """Draw the last state and end the line."""
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

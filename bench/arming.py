"""The operator's side of a run's safety: a typed ``yes`` before a motor may spin, and
SIGTERM as a clean stop (the client stops the motor on the way out)."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import TextIO

from bench.errors import ArmingRefusedError, TerminatedError


def confirm_arming(
    assume_yes: bool, stdin: TextIO | None = None, stderr: TextIO | None = None
) -> None:
    """Ask the user to type ``yes`` before a motor may spin (skipped with ``--yes``)."""
    if assume_yes:
        return
    stdin = stdin or sys.stdin
    stderr = stderr or sys.stderr
    stderr.write(
        "The motor will spin. Fasten it, clear the propeller's path, and type yes to arm: "
    )
    stderr.flush()
    answer = stdin.readline()
    if answer.strip().lower() != "yes":
        raise ArmingRefusedError(f"arming not confirmed (got {answer.strip()!r}); nothing spun")


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into :class:`TerminatedError` in the main thread, for clean stops."""

    def handler(signum: int, frame: object) -> None:
        raise TerminatedError("terminated by SIGTERM; motor stopped")

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)

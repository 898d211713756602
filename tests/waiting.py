"""Waiting in tests on a condition, with a deadline: never a fixed sleep, never a measure of
how long something took."""

import time

WAIT_S = 10.0
"""Wall-clock patience for something a rig or a board is to do (generous: a loaded machine
may be slow; what the test judges is in board or simulated time, not this)."""
POLL_S = 0.01


def wait_for(condition, wait_s=WAIT_S):
    """Poll ``condition`` until it is truthy or ``wait_s`` of wall time passes; its last
    value."""
    deadline = time.monotonic() + wait_s
    while not (value := condition()) and time.monotonic() < deadline:
        time.sleep(POLL_S)
    return value

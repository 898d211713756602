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


PATIENT_LINK = {"sample_timeout_s": WAIT_S, "reply_timeout_s": WAIT_S, "ready_timeout_s": WAIT_S}
"""``BenchClient.open``'s host-time timeouts for a silent board, at this patience: a rig that
is only waiting for a core on a busy machine is not what a test guards against, unless it
sets those timeouts itself (tests/test_bench_rig.py and perf_bench_faults.py time them)."""
STEPPED_LINK = {**PATIENT_LINK, "window_clock": "step"}
"""The same, to drive a lock-step rig (``RigOptions(lockstep=True)``): its samples then
follow the host's steps, not the machine's load."""

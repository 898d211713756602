"""CPU and latency figures of the control tick."""

from __future__ import annotations

import os


def _cpu_times_s() -> tuple[float, float]:
    """User and system CPU time of this process so far, s."""
    t = os.times()
    return t.user, t.system

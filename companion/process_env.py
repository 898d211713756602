"""What a console script sets in its environment before anything loads numpy or pymavlink.

Kept free of imports beyond ``os``: it must run first.
"""

from __future__ import annotations

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""One BLAS thread: the matrices here are at most 7 x 7, and after a call an idle OpenBLAS
worker spins on a core for a while, the core the control loop or the simulator needs (a
real-time flight with a matrix exponential every 40 ms kept one busy)."""


def prepare() -> None:
    """MAVLink 2 framing and one BLAS thread, unless the user's environment says otherwise."""
    os.environ.setdefault("MAVLINK20", "1")
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")

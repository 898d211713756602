"""Log axes a reader can read, shared by the report's figures and the demo's plots (pure)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

LOG_FLOOR_DECADES = 10
"""A log axis shows at most this many decades below the largest value: exact zeros and
round-off (P's off-diagonal entries start at exactly 0) would drag it to 1e-300."""


def positive_or_nan(values: np.ndarray) -> np.ndarray:
    """``values`` with every non-positive or non-finite entry as NaN (a gap on a log axis)."""
    out = np.asarray(values, dtype=float).copy()
    out[~np.isfinite(out) | (out <= 0.0)] = np.nan
    return out


def log_limits(arrays: Sequence[np.ndarray]) -> tuple[float, float] | None:
    """Y limits for a log axis: whole decades around the positive values, reaching at most
    :data:`LOG_FLOOR_DECADES` below the largest; None when there is nothing positive."""
    data = np.concatenate([np.ravel(positive_or_nan(a)) for a in arrays]) if arrays else []
    data = np.asarray(data)[np.isfinite(data)]
    if data.size == 0:
        return None
    hi = float(np.max(data))
    lo = max(float(np.min(data)), hi * 10.0**-LOG_FLOOR_DECADES)
    return 10.0 ** np.floor(np.log10(lo)), 10.0 ** np.ceil(np.log10(hi) + 1e-12)

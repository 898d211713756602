"""The companion's one error root.

Every error the companion raises on purpose (bad vehicle files, trajectories, options, key
files, links, logs) is a :class:`CompanionError`, so a command-line entry point catches this
one class and prints its message as one line. Each concrete error also keeps the built-in
base it always had (``ValueError``, ``OSError``, ``RuntimeError``), so code that caught that
still does.
"""

from __future__ import annotations


class CompanionError(Exception):
    """Base of every error the companion raises on purpose; its message is one line."""

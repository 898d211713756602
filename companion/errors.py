"""The root of every error the companion raises on purpose: a CLI catches only it.

Every error the companion raises on purpose (bad vehicle files, trajectories, options, key
files, links, logs) is a :class:`CompanionError`, so a command-line entry point catches this
one class and prints its message as one line. Some also keep a built-in base
(``ValueError``, ``OSError``, ``RuntimeError``), so code that caught that still does.
"""

from __future__ import annotations


class CompanionError(Exception):
    """Base of every error the companion raises on purpose; its message is one line."""

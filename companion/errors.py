"""The root of every error the companion raises on purpose: a CLI catches only it."""

from __future__ import annotations


class CompanionError(Exception):
    """Base of every error the companion raises on purpose."""

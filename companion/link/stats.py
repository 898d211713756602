"""The link's counters: written by its receive path and transport, reported at the end of a
flight."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LinkStats:
    """Counters of the link, reported at the end of a flight."""

    received: int = 0
    sent: int = 0
    bad_packets: int = 0
    foreign: int = 0
    """Messages from another system or component than the vehicle's."""
    foreign_address: int = 0
    """Datagrams from another UDP address than the vehicle's (dropped unread)."""
    command_resends: int = 0
    repeats: int = 0
    """Datagrams equal to one just received: a lock-step vehicle's answer sent again."""
    statustexts: list[str] = field(default_factory=list)

"""The flood probe: on the motor path, one state in every few left unanswered, so that a
per-motor flood losing every race to our commands is flown, echoed and seen.

A vehicle flies its newest setpoint at each controller cycle. A third party's per-motor
setpoint that arrives after a state went out and before the companion's answer to it is
replaced by that answer before the next cycle; a flood sent on its own clock at the cycle's
rate stays in that phase for seconds, is never flown and no echo can show it. Its first
frame in another phase would be flown at once, though, and nothing in the vehicle tells
the two phases apart but the order of arrival.

So once every ``every_ticks`` control ticks the companion sends nothing for the state it
got. At the vehicle's next cycle its newest setpoint is then ours of the tick before, flown
for one more period (a vehicle flying only our commands sees a zero-order hold of two
periods instead of one), or someone else's that arrived since, which the motor outputs echo
and the follow monitor judges foreign. The next tick's state is a period later, so the law
and its identifier see a period of twice the length with the command that was flown over
it: the identification stays exact.

Only where a flood could be flown: the motor path, in real time (a lock-step vehicle
advances only on our setpoints) and unsigned (a signed vehicle flies no unsigned frame).
"""

from __future__ import annotations

FLOOD_PROBE_EVERY_TICKS = 10
"""Ticks per state left unanswered: at 250 Hz one in 40 ms, so a flood in the losing phase
is flown within 44 ms of its first frame (the detection target is 100 ms). One period in ten
flown on a command a period old moved the real-time figure-eight's tracking RMS by less
than its spread from flight to flight (docs/safety.md, "Measured")."""


class FloodProbe:
    """Which due control ticks go unanswered (see the module docstring).

    ``every_ticks`` 0: none."""

    def __init__(self, every_ticks: int) -> None:
        if every_ticks < 0 or every_ticks == 1:
            raise ValueError(f"every_ticks must be 0 (never) or at least 2, got {every_ticks}")
        self.every_ticks = every_ticks
        self._since = 0
        self.skipped = 0
        """Ticks left unanswered so far."""

    def skip(self) -> bool:
        """A control tick is due: True when its state is to go unanswered."""
        if self.every_ticks == 0:
            return False
        self._since += 1
        if self._since < self.every_ticks:
            return False
        self._since = 0
        self.skipped += 1
        return True

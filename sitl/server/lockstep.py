"""The lock-step pacing policy: when the simulated clock stands, when it free-runs, and what
a setpoint sent again is.

Pure: wall times (seconds on one monotonic clock), the armed state and setpoint stamps in,
decisions out. The server (:class:`~sitl.server.mavlink_server.MavlinkServer`) keeps the I/O:
it advances the simulation, restarts its real-time clock, resends telemetry, counts and logs
as the decisions say. docs/sitl.md ("Lock-step", "Lock-step and the wall clock") describes
the behaviour.
"""

from __future__ import annotations

import enum

STAMP_RESOLUTION_S = 1e-3
"""Setpoint stamps are compared in whole milliseconds (SET_ATTITUDE_TARGET's unit)."""


class Pace(enum.Enum):
    """What the lock-step clock does now."""

    STANDS = "stands"
    """It waits for the next setpoint."""
    FREE_RUN_BEGINS = "free-run begins"
    """No setpoint for the timeout while armed: from now it runs in real time."""
    FREE_RUNS = "free-runs"
    """It still runs in real time (armed, or not yet on the ground)."""
    FREE_RUN_ENDS = "free-run ends"
    """Disarmed on the ground after a free-run: it stands again."""

    @property
    def clock_runs(self) -> bool:
        """True while the simulation follows the wall clock."""
        return self in (Pace.FREE_RUN_BEGINS, Pace.FREE_RUNS)


class Lockstep:
    """The pacing state of one lock-step server: the last setpoint's wall time, the step it
    made, whether the clock free-runs.

    ``timeout_s``: wall seconds without a setpoint while armed before the free-run;
    ``period_s``: one lock-step period of simulated time; ``heartbeat_period_s``: the wall
    heartbeats' period; ``now_s``: the wall time the clock starts standing at.
    """

    def __init__(
        self, timeout_s: float, period_s: float, heartbeat_period_s: float, now_s: float
    ) -> None:
        self.timeout_s = timeout_s
        self.heartbeat_period_s = heartbeat_period_s
        self.stamps_tell_steps = period_s >= STAMP_RESOLUTION_S
        """One period spans at least a stamp's resolution, so consecutive steps' telemetry
        (time_boot_ms) and the setpoints answering it carry different stamps."""
        self.free_running = False
        self._last_setpoint_s = now_s
        self.free_run_at_s = now_s + timeout_s
        """Wall time at which the standing clock free-runs if the vehicle is armed (the
        last setpoint's, or resend's, plus the timeout)."""
        self._last_step: tuple[int, int] | None = None
        """(system id, stamp in ms) of the setpoint that made the last step."""
        self._stepped = False

    def start(self, now_s: float) -> None:
        """The server starts serving at ``now_s``: the timeout counts from there."""
        self._alive(now_s)

    def _alive(self, now_s: float) -> None:
        self._last_setpoint_s = now_s
        self.free_run_at_s = now_s + self.timeout_s

    def pace(self, now_s: float, armed: bool, on_ground: bool) -> Pace:
        """What the clock does at ``now_s``: it free-runs after ``timeout_s`` without a
        setpoint while armed, until the vehicle is disarmed on the ground (``on_ground`` is
        read only while it free-runs)."""
        if self.free_running:
            if not armed and on_ground:
                self.free_running = False
                return Pace.FREE_RUN_ENDS
            return Pace.FREE_RUNS
        if armed and now_s > self.free_run_at_s:
            self.free_running = True
            return Pace.FREE_RUN_BEGINS
        return Pace.STANDS

    def is_resend(self, src_system: int, stamp_ms: int, now_s: float) -> bool:
        """True for a setpoint sent again: the server answers it with the last step's
        telemetry and neither applies it nor steps.

        A client that stamps each setpoint with the time of the telemetry it answers (as
        ``companion fly`` does) resends it when that telemetry is late. The same nonzero
        stamp from the system that made the last step is that setpoint again: it neither
        advances the clock a second time nor replaces what the step flew, and the step's
        telemetry is sent again (in case that was lost). So a slow client and a lost datagram
        cost wall time only, never a step. A resend counts as a sign of life (no free-run).
        A client that stamps 0 (no time) is stepped on every setpoint; so is every client
        when a period is shorter than a stamp's millisecond (two steps' telemetry can share
        a time_boot_ms, and the answer to the second would be taken for the first sent
        again, for ever), and while the clock free-runs."""
        if self.free_running or stamp_ms == 0 or not self.stamps_tell_steps:
            return False
        step = (src_system, stamp_ms)
        if step != self._last_step:
            self._last_step = step
            return False
        self._alive(now_s)
        return True

    def stepped(self, now_s: float) -> bool:
        """A setpoint (not a resend) stepped the clock at ``now_s``; True if it ended a
        free-run (lock-step resumes)."""
        self._alive(now_s)
        self._stepped = True
        resumed, self.free_running = self.free_running, False
        return resumed

    def wall_heartbeats(self, now_s: float) -> bool:
        """True if heartbeats go out on the wall clock: no client steps the clock (no step
        within the last heartbeat period).

        While one does, its heartbeats are the simulated clock's stream; one sent on the wall
        clock would reach the client at a point of its stream that depends on the machine's
        load. Once it stops stepping (after its flight, still waiting for the heartbeat that
        says disarmed), the wall's heartbeats resume within a period."""
        return not (self._stepped and now_s - self._last_setpoint_s <= self.heartbeat_period_s)

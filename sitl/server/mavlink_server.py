"""The SITL's MAVLink shell: a simulated PX4 quadrotor answering on UDP.

:class:`MavlinkServer` drives a :class:`~sitl.simulation.Simulation` (pure, no I/O) and owns
the sockets and the clocks: it decodes MAVLink 2 from every endpoint, turns messages into flight
controller calls, advances the simulation in real time (deadline scheduler, speed factor) or
in lock-step (one control period per setpoint received) and sends the telemetry that is due,
stamped with the simulator's clock. When the lock-step clock stands or free-runs and what
a setpoint sent again is are :class:`~sitl.server.lockstep.Lockstep`'s decisions.

Frames: the simulation is in the paper's NWU/FLU; everything on the wire is NED/FRD,
converted with :mod:`companion.frames` only.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket
import sys
import time
from struct import error as struct_error
from typing import Any, TextIO

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from companion import wire
from companion.signing import LinkSigning
from sitl import fc as fcm
from sitl.errors import ServerError
from sitl.fc import Reply, Result, Severity
from sitl.server import arrivals
from sitl.server.arrivals import MAX_DATAGRAM, Arrival
from sitl.server.clock import RealtimeClock
from sitl.server.config import ServerConfig, ServerStats
from sitl.server.decode import decode_frame
from sitl.server.endpoint import COMPONENT_ID, SYSTEM_ID, Address, Endpoint
from sitl.server.handlers import Handler, RequestHandlers
from sitl.server.lockstep import Lockstep, Pace
from sitl.server.reporter import Reporter
from sitl.server.telemetry import DEFAULT_RATES_HZ, HEARTBEAT_WALL_PERIOD_S, Telemetry
from sitl.simulation import Simulation

US_PER_MS = 1000.0
SELECT_MAX_S = 0.2
FORWARDED_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT,
        mavlink.MAVLINK_MSG_ID_DEBUG,
        mavlink.MAVLINK_MSG_ID_DEBUG_VECT,
        mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
        mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    }
)
"""Messages another component (the companion) sends that are passed on, frame as received, to
every other endpoint with a peer, as PX4 does with MAVLink forwarding on (MAV_x_FORWARD): a
ground station on 14550 sees the companion's reports. Only reports: forwarding heartbeats
or commands would let one client see another as a vehicle."""
_COMMAND_IDS = frozenset({mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT})
_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
_CONTROLLING = frozenset(
    {"COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "HIL_ACTUATOR_CONTROLS", "SET_ATTITUDE_TARGET"}
)
"""Frames that control the vehicle: the first accepted from each system is stamped."""
_SETPOINT_LAYOUTS = {m.id: m for m in (wire.HIL_ACTUATOR_CONTROLS, wire.SET_ATTITUDE_TARGET)}


class MavlinkServer:
    """The SITL's MAVLink server (see the module docstring).

    Typical use: ``server = MavlinkServer(sim, config); server.open(); server.run()``;
    :meth:`stop` may be called from another thread (tests run the server in a thread).
    """

    def __init__(self, sim: Simulation, config: ServerConfig, log: TextIO | None = None) -> None:
        self.sim = sim
        self.config = config
        self.reporter = Reporter(log if log is not None else sys.stderr)
        self.stats = ServerStats()
        self._trusted = config.trusted_sysids
        self._signing: LinkSigning | None = None
        if config.signing_key is not None:
            self._signing = LinkSigning(config.signing_key)
            self.stats.signing = self._signing.counters
        self.endpoints: list[Endpoint] = []
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self.period_ticks = sim.ticks_for(1.0 / config.lockstep_rate_hz)
        self.clock = RealtimeClock(
            sim.physics_rate_hz * config.speed,
            self.period_ticks / sim.physics_rate_hz / config.speed,
        )
        self.lockstep: Lockstep | None = None
        """The lock-step pacing policy (None: real time)."""
        if config.lockstep:
            self.lockstep = Lockstep(
                config.lockstep_timeout_s,
                self.period_ticks / sim.physics_rate_hz,
                HEARTBEAT_WALL_PERIOD_S,
                time.monotonic(),
            )
        self._setpoint_source: int | None = None
        """System id of the newest setpoint taken (stats.first_flown_s)."""
        self._unflown_source: int | None = None
        """System id of the newest accepted setpoint when no flight-controller cycle has
        flown it yet and none has flown one of that system's before (None otherwise)."""
        self._duration_ticks = (
            None if config.duration_s is None else sim.ticks_for(config.duration_s)
        )
        self.finished = False
        self.telemetry = Telemetry(sim)
        self.requests = RequestHandlers(
            sim, self.telemetry, self.stats, self.reporter, self._statustext, self._flush_events
        )
        self._handlers: dict[int, Handler] = {
            mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS: self._on_actuator_controls,
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            **self.requests.table(),
        }

    # ------------------------------------------------------------ life cycle

    def open(self) -> list[str]:
        """Bind every endpoint; returns their descriptions with the ports actually bound."""
        try:
            for spec in self.config.endpoints:
                self.endpoints.append(Endpoint(spec, DEFAULT_RATES_HZ))
        except ServerError:
            self.close()
            raise
        if self._signing is not None:
            now = time.time()
            for link_id, ep in enumerate(self.endpoints):
                # ep.mav signs what goes out, ep.parser checks what comes in
                self._signing.attach(ep.mav, link_id=link_id, unix_time_s=now)
                self._signing.attach(
                    ep.parser, link_id=link_id, unix_time_s=now, sign_outgoing=False
                )
                ep.fast_pack = False
        for ep in self.endpoints:
            arrivals.enable(ep.sock)
        if not self._trusted:
            self.reporter.log(
                "trust",
                "warning: no --trust-sysid given: commands, parameters and setpoints from any "
                "system id are obeyed (as PX4 does)",
                limited=False,
            )
        return [ep.describe() for ep in self.endpoints]

    def close(self) -> None:
        """Close every socket."""
        for ep in self.endpoints:
            ep.sock.close()
        self.endpoints = []
        self._wake_r.close()
        self._wake_w.close()

    def stop(self) -> None:
        """Ask :meth:`run` to return (thread-safe)."""
        self._stop = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    @property
    def ready_line(self) -> str:
        """The line ``sitl serve`` prints once the sockets are bound."""
        mode = (
            f"lockstep {self.config.lockstep_rate_hz:g} Hz"
            if self.config.lockstep
            else f"realtime x{self.config.speed:g}"
        )
        eps = " ".join(ep.describe() for ep in self.endpoints)
        return f"sitl: ready {eps} ({mode}, physics {self.sim.physics_rate_hz:g} Hz)"

    def run(self) -> int:
        """Serve until :meth:`stop` or the configured duration; returns the exit status 0."""
        if not self.endpoints:
            self.open()
        now = time.monotonic()
        self.clock.start(now, self.sim.tick)
        lockstep = self.lockstep
        if lockstep is not None:
            lockstep.start(now)
        self._send_due_telemetry()
        poller = select.poll()
        by_fd: dict[int, Endpoint | None] = {self._wake_r.fileno(): None}
        for ep in self.endpoints:
            by_fd[ep.sock.fileno()] = ep
        for fd in by_fd:
            poller.register(fd, select.POLLIN)
        # real time: every endpoint is read at the top of the loop, in arrival order
        in_arrival_order = lockstep is None
        while not self._stop and not self.finished:
            now = time.monotonic()
            if lockstep is None:
                self.serve_due(now)
                timeout = self.clock.next_deadline - time.monotonic()
            else:
                fc = self.sim.fc
                # the land detector matters only to a free-run (the standing loop is hot)
                on_ground = lockstep.free_running and fc.landed_state == fcm.LandedState.ON_GROUND
                pace = lockstep.pace(now, fc.armed, on_ground)
                if pace is not Pace.STANDS and self._free_run(lockstep, pace, now):
                    self._catch_up(self.clock.ticks_due(now, self.sim.tick), [])
                    timeout = self.clock.next_deadline - time.monotonic()
                else:
                    timeout = lockstep.free_run_at_s - now if fc.armed else SELECT_MAX_S
            if lockstep is None or lockstep.wall_heartbeats(now):
                self.telemetry.wall_heartbeats(self.endpoints, now)
            timeout = min(max(timeout, 0.0), SELECT_MAX_S)
            try:
                events = poller.poll(timeout * 1000.0)
            except InterruptedError:
                continue
            for fd, _ in events:
                ep = by_fd[fd]
                if ep is None:
                    self._drain_wake()
                elif not in_arrival_order:
                    self._receive(ep)
        return 0

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(64):
                pass
        except (BlockingIOError, OSError):
            pass

    def _free_run(self, lockstep: Lockstep, pace: Pace, now: float) -> bool:
        """Act on a free-run's ``pace`` (its start, its end); True while the clock runs."""
        if pace is Pace.FREE_RUN_BEGINS:
            self.stats.free_run_episodes += 1
            self.clock.start(now, self.sim.tick)
            self.reporter.log(
                "lockstep",
                f"lock-step: no setpoint for {lockstep.timeout_s:g} s while armed, "
                "running in real time",
                limited=False,
            )
        elif pace is Pace.FREE_RUN_ENDS:
            self.reporter.log(
                "lockstep", "lock-step: vehicle disarmed, clock frozen", limited=False
            )
        return pace.clock_runs

    def _advance(self, ticks: int) -> None:
        if self._duration_ticks is not None:
            ticks = min(ticks, self._duration_ticks - self.sim.tick)
        if ticks > 0:
            if self._unflown_source is not None:
                self._note_flown(ticks)
            self.sim.advance(ticks)
        self._send_due_telemetry()
        if self._duration_ticks is not None and self.sim.tick >= self._duration_ticks:
            self.finished = True

    def _note_flown(self, ticks: int) -> None:
        """The next ``ticks`` run a controller cycle: it flies the newest setpoint."""
        sim = self.sim
        cycle = -(-sim.tick // sim.fc_every) * sim.fc_every
        if cycle < sim.tick + ticks:
            source, self._unflown_source = self._unflown_source, None
            assert source is not None
            self.stats.first_flown_s.setdefault(source, cycle / sim.physics_rate_hz)

    def serve_due(self, now: float) -> None:
        """Real time: take every datagram waiting at any endpoint, in arrival order, and run
        the physics due by the wall time ``now`` (see :meth:`_catch_up`)."""
        waiting = arrivals.waiting(self.endpoints, self.reporter)
        self._catch_up(self.clock.ticks_due(now, self.sim.tick), waiting)

    def _catch_up(self, ticks: int, waiting: list[Arrival]) -> None:
        """:meth:`_advance` for the real-time clock, in steps that end where telemetry falls
        due: after a late wake-up the messages still carry the simulator time they were due
        at, not the catch-up's end. The ``waiting`` datagrams (arrival order) are taken as
        the clock reaches them: each before the first controller cycle that ran no earlier
        than its arrival (on time, a cycle runs at the end of its period, once the wall clock
        reached the next), so a late wake-up flies what arrived before each cycle it runs."""
        sim = self.sim
        us_per_tick = 1e6 / sim.physics_rate_hz
        end = sim.tick + ticks
        every = sim.fc_every
        taken = 0
        while taken < len(waiting) or (sim.tick < end and not self.finished):
            if taken < len(waiting):
                # the cycle that runs at the end of the period the datagram arrived in
                cycle = self.clock.tick_at(waiting[taken][0]) // every * every
                if cycle <= sim.tick or sim.tick >= end or self.finished:
                    self._take(waiting[taken])
                    taken += 1
                    continue
            else:
                cycle = end
            next_due_us = min(
                (ep.next_any_due_us for ep in self.endpoints if ep.remotes),
                default=1 << 62,
            )
            to_due = math.ceil((next_due_us - sim.t_us) / us_per_tick - 1e-9)
            self._advance(max(1, min(end - sim.tick, to_due, cycle - sim.tick)))

    # ------------------------------------------------------------ receiving

    def _take(self, arrival: Arrival) -> None:
        self.stats.datagrams += 1
        self._handle_datagram(arrival[2], arrival[3], arrival[4])

    def _receive(self, ep: Endpoint) -> None:
        while True:
            try:
                data, addr = ep.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # e.g. ICMP port unreachable reported on a later receive: keep serving
                self.reporter.log("recv", f"{ep.describe()}: receive error: {exc}")
                return
            self.stats.datagrams += 1
            self._handle_datagram(ep, data, addr[:2])
            if self._stop or self.finished or self.config.lockstep:
                # lock-step: back to poll (level-triggered) rather than a receive that
                # would almost always find the socket empty while the client thinks
                return

    def _handle_datagram(self, ep: Endpoint, data: bytes, addr: Address) -> None:
        # the lock-step's usual datagram is one setpoint frame: decoded without a copy (never
        # with signing on: the fast decoder does not check signatures)
        signed = self._signing is not None
        fast = None if signed else wire.decode_frame(data, _SETPOINT_LAYOUTS)
        if fast is not None and self._fast_setpoint(ep, addr, fast):
            return
        frames_in, garbage = wire.split_frames(data)
        if garbage:
            self.stats.garbage_bytes += garbage
            self.reporter.log(
                "garbage", f"{garbage} bytes of non-MAVLink data from {addr[0]}:{addr[1]} dropped"
            )
        for frame in frames_in:
            fast = None if signed else wire.decode_frame(frame, _SETPOINT_LAYOUTS)
            if fast is not None and self._fast_setpoint(ep, addr, fast):
                continue
            msg = decode_frame(ep.parser, frame, addr, self.stats, self.reporter)
            if msg is None:
                continue
            if msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == COMPONENT_ID:
                continue  # our own traffic looped back
            if not self._accept_source(ep, addr, msg.get_srcSystem(), msg.get_type()):
                if msg.get_msgId() in _COMMAND_IDS and self.requests.addressed_to_us(msg):
                    self._deny_untrusted_command(ep, addr, msg)
                continue
            if msg.get_msgId() in FORWARDED_IDS:
                self._forward(ep, frame)
            handler = self._handlers.get(msg.get_msgId())
            if handler is None:
                continue
            try:
                handler(ep, msg, addr)
            except (struct_error, ValueError, TypeError, OverflowError, IndexError) as exc:
                # a defect, not an input error: counted (the fuzz tests expect none) and the
                # server keeps serving
                self.stats.handler_errors += 1
                self.reporter.log(
                    "handler", f"{msg.get_type()} from {addr[0]}:{addr[1]} not handled: {exc!r}"
                )

    def _forward(self, source: Endpoint, frame: bytes) -> None:
        for ep in self.endpoints:
            if ep is not source and ep.remotes:
                ep.send_bytes(frame)
                self.stats.forwarded += 1

    def _accept_source(self, ep: Endpoint, addr: Address, src_system: int, what: str) -> bool:
        """True for a frame from a trusted system id; its sender becomes a partner if room."""
        if self._trusted and src_system not in self._trusted:
            self.stats.untrusted += 1
            self.reporter.log(
                "untrusted",
                f"{what} from untrusted system {src_system} ({addr[0]}:{addr[1]}) refused",
            )
            return False
        if not ep.admit(addr, time.monotonic()):
            self.stats.foreign_peers += 1
            self.reporter.log(
                "peers",
                f"{what} from {addr[0]}:{addr[1]} ignored: {ep.describe()} already answers "
                f"{len(ep.partners)} peers",
            )
            return False
        if what in _CONTROLLING:
            self.stats.first_frame_s.setdefault(src_system, self.sim.t_s)
        self._setpoint_source = src_system
        return True

    def _deny_untrusted_command(self, ep: Endpoint, addr: Address, msg: Any) -> None:
        self.stats.rejected_commands += 1
        ack = ep.mav.command_ack_encode(
            msg.command,
            int(Result.DENIED),
            0,
            0,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )
        ep.reply(addr, ack)

    def _fast_setpoint(
        self, ep: Endpoint, addr: Address, decoded: tuple[wire.MessageLayout, int, int, tuple]
    ) -> bool:
        """Apply a setpoint :func:`companion.wire.decode_frame` decoded; False: not handled
        here (looped back, addressed elsewhere), the full parser's path takes it."""
        layout, src_system, src_component, f = decoded
        if src_system == SYSTEM_ID and src_component == COMPONENT_ID:
            return False
        if layout is wire.HIL_ACTUATOR_CONTROLS:
            # (time_usec, flags, controls x16, mode)
            self.stats.messages += 1
            if not self._accept_source(ep, addr, src_system, "HIL_ACTUATOR_CONTROLS"):
                return True
            if self._retransmitted(ep, addr, src_system, round(f[0] / US_PER_MS)):
                return True
            armed_flag = bool(f[18] & _SAFETY_ARMED)
            reply = self.sim.fc.actuator_setpoint(self.sim.t_s, f[2:18], armed_flag)
        else:
            # (time_boot_ms, q x4, roll, pitch, yaw rate, thrust, target sys, comp, type mask)
            if f[9] not in (0, SYSTEM_ID) or f[10] not in (0, COMPONENT_ID):
                return False
            self.stats.messages += 1
            if not self._accept_source(ep, addr, src_system, "SET_ATTITUDE_TARGET"):
                return True
            if self._retransmitted(ep, addr, src_system, f[0]):
                return True
            reply = self.sim.fc.attitude_setpoint(self.sim.t_s, f[1:5], f[5:8], f[8], f[11])
        self._setpoint_done(reply)
        return True

    # ------------------------------------------------------------ setpoints

    def _retransmitted(self, ep: Endpoint, addr: Address, src_system: int, stamp_ms: int) -> bool:
        """Lock-step: True for a setpoint sent again (:meth:`Lockstep.is_resend`); the last
        step's telemetry goes out again to its sender."""
        lockstep = self.lockstep
        if lockstep is None or not lockstep.is_resend(src_system, stamp_ms, time.monotonic()):
            return False
        self.stats.lockstep_retransmissions += 1
        for datagram in ep.last_batch:
            ep.send_to(datagram, addr)
        return True

    def _setpoint_done(self, reply: Reply) -> None:
        self.stats.setpoints += 1
        if reply is not fcm.ACCEPTED and not reply.accepted:
            self.stats.rejected_setpoints += 1
            if self.reporter.log("setpoint", reply.reason):
                self._statustext(Severity.WARNING, reply.reason)
        else:
            source = self._setpoint_source
            # only a system's first flown cycle is recorded: the rest need no bookkeeping
            self._unflown_source = None if source in self.stats.first_flown_s else source
        if self.lockstep is not None:
            if self.lockstep.stepped(time.monotonic()):
                self.reporter.log(
                    "lockstep", "lock-step: setpoints back, lock-step resumed", limited=False
                )
            self.stats.lockstep_steps += 1
            self._advance(self.period_ticks)
        else:
            self._flush_events()

    def _on_actuator_controls(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if self._retransmitted(ep, addr, msg.get_srcSystem(), round(msg.time_usec / US_PER_MS)):
            return
        armed_flag = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        reply = self.sim.fc.actuator_setpoint(self.sim.t_s, msg.controls, armed_flag)
        self._setpoint_done(reply)

    def _on_set_attitude_target(self, ep: Endpoint, msg: Any, addr: Address) -> None:
        if not self.requests.addressed_to_us(msg):
            return
        if self._retransmitted(ep, addr, msg.get_srcSystem(), msg.time_boot_ms):
            return
        reply = self.sim.fc.attitude_setpoint(
            self.sim.t_s,
            msg.q,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust,
            msg.type_mask,
        )
        self._setpoint_done(reply)

    # ------------------------------------------------------------ sending

    def _statustext(self, severity: Severity, text: str) -> None:
        self.telemetry.statustext(self.endpoints, severity, text, self.stats.messages)

    def _flush_events(self) -> None:
        for event in self.sim.fc.take_events():
            self.reporter.log("event", f"t={event.t_s:.3f} s: {event.text}", limited=False)
            self._statustext(event.severity, event.text)

    def _send_due_telemetry(self) -> None:
        if self.sim.fc.events:
            self._flush_events()
        self.telemetry.send_due(self.endpoints)

"""Does the vehicle fly what was sent? Its echoes (ATTITUDE_TARGET, the motor outputs)
against the setpoints the companion sent.

Pure: numbers in, a verdict (:class:`~companion.telemetry_gate.GateVerdict`) out; the
runtime tells it what it sent and what came back, each stamped with vehicle time. The
plausibility of the telemetry itself is :mod:`companion.telemetry_gate`'s question.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from companion.telemetry_gate import PASS, GateVerdict

FOLLOW_HISTORY = 64
"""Setpoints kept for matching echoes (0.25 s at 250 Hz): an echo shows one sent since the
newest one the vehicle is known to have (a real-time vehicle reports a little late)."""
MOTOR_HOLD_AFTER_S = 0.02
"""How long after a per-motor command arrived the vehicle may stop flying it on its own: the
SITL's COM_MOT_EXP_T (20 ms) expires it and holds level (PX4 holds an offboard actuator
setpoint until COM_OF_LOSS_T, so this is the shorter of the two)."""
ATTITUDE_HOLD_AFTER_S = 0.5
"""The same for an attitude setpoint: PX4 flies it until COM_OF_LOSS_T (1 s by default),
ArduPilot until GUID_TIMEOUT (3 s)."""
FAR_ECHOES_KEPT = 64
"""Motor echoes far from every command sent kept for the interleaved-flood rule (its window,
``FollowLimits.interleaved_window_s``, holds 63 cycles at 250 Hz)."""


@dataclass(frozen=True)
class FollowLimits:
    """How closely the vehicle's reports must echo what was sent."""

    attitude_rad: float = 0.1
    """ATTITUDE_TARGET's attitude against a sent SET_ATTITUDE_TARGET's beyond this: not ours
    (an attacker's setpoint is tilted tenths of a radian)."""
    thrust: float = 0.05
    """ATTITUDE_TARGET's thrust (fraction 0..1) against the sent one. The vehicle reports the
    thrust its mixer achieved, which saturation moves either way by any amount (a motor
    clipped at its top lowers it, one clipped at idle raises it: an aggressive manoeuvre's
    torque demands), so the thrust is judged only for an attitude that is not exactly
    (``exact_attitude_rad``) a sent one."""
    motor_command: float = 0.15
    """A reported motor output (normalised 0..1) beyond this from every sent
    HIL_ACTUATOR_CONTROLS: not ours (an output mapping with a thrust curve or a slew limit,
    as PX4's may have, stays within it)."""
    exact_motor: float = 0.002
    """A reported motor output within this of a sent one (2 us of a 1000 us PWM span: float32
    and whole-microsecond rounding) is that command: the vehicle had received it."""
    exact_attitude_rad: float = 0.001
    """ATTITUDE_TARGET's attitude within this of a sent one is that setpoint (PX4 and the SITL
    echo the quaternion received, as float32)."""
    foreign_tilt_rad: float = 0.1
    """Motor path: an ATTITUDE_TARGET tilted beyond this from level is no target of ours
    nor of the vehicle's own level hold (both level): someone else's attitude setpoint."""
    interleaved_window_s: float = 0.25
    """Vehicle time over which the same far motor outputs on both sides of a cycle that flew
    our command are paired (the interleaved-flood rule): a flood locked near the phase where
    ours replaces it is flown only now and then, and it is the float-for-float equality
    across our command, not the nearness in time, that tells it from a hold."""
    outputs_off: float = 0.01
    """Reported motor outputs all at or below this (normalised) are off."""
    disarmed: float = -0.5
    """Reported motor outputs all below this (normalised: well below pwm_min) are a disarmed
    vehicle's."""


def tilt_rad(q: list[float]) -> float:
    """The angle between a unit quaternion's (w, x, y, z) body z axis and the vertical."""
    _, x, y, _ = q
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def quat_angle_rad(q1: list[float], q2: list[float]) -> float:
    """The rotation angle between two unit quaternions (w, x, y, z), in [0, pi]."""
    n1 = math.sqrt(sum(v * v for v in q1))
    n2 = math.sqrt(sum(v * v for v in q2))
    if not (n1 > 0 and n2 > 0):
        return math.pi
    dot = abs(sum(a * b for a, b in zip(q1, q2, strict=True))) / (n1 * n2)
    return 2.0 * math.acos(min(1.0, dot))


class FollowMonitor:
    """Compares the vehicle's echoes (ATTITUDE_TARGET, motor outputs) with the setpoints sent.

    Pure: the runtime tells it what it sent, each setpoint stamped with the vehicle time of
    the state it answers (:meth:`sent_attitude`, :meth:`sent_motors`, or :meth:`forget` after
    anything else, such as a level hold), and each echo with its vehicle time, in arrival
    order. An echo is

    - *ours* when it equals a sent setpoint (``exact_*``; of equal ones the oldest sent since
      the last proven one counts). It proves a lower bound on when the vehicle received the
      setpoint it flies: no earlier than the state the setpoint answers, and, for a motor
      output that differs from the previous echo, no earlier than that echo (the mixer's
      output at that cycle was not this command). A vehicle flies its newest setpoint until
      ``hold_after_s`` after receiving it, so up to that bound plus ``hold_after_s`` it
      cannot be holding on its own: its output is a setpoint's, ours or someone else's;
    - *near* when within the loose limits of one: not judged (an inexact output mapping, or
      the vehicle's own level hold after a late setpoint);
    - *foreign* when far from every setpoint sent since the newest proven one while the
      vehicle cannot be holding on its own: someone else's setpoint, and the verdict. One is
      enough: the exact echo proves the vehicle flies a setpoint, not its own hold, and the
      history holds every one sent since (a flood flown once in a while between ours gives
      no second echo for a long time).

    A foreign-looking echo while nothing is proven recent enough (after a late setpoint,
    before the first match) says nothing: the vehicle may be holding level on its own;
    unless it repeats the previous cycle's motor outputs float for float, none at a limit,
    on a link that does not round them (below), once the vehicle has flown a motor command
    of ours (even before a :meth:`forget`: a vehicle that flies only a flood after the
    companion's own level hold shows no match again): a setpoint passed straight through
    (a level hold's controller never repeats so), and so foreign as well.

    A flood flown in single cycles between ours needs no proof of recent receipt either:
    two motor echoes far from every command sent (beyond ``motor_command``), equal float
    for float, none at a limit, at most ``interleaved_window_s`` apart, with an exact echo
    of ours between them, are both foreign, and the verdict. A flood repeats its one setpoint; the vehicle's
    own hold is a controller's output and does not repeat an unrounded 4-vector, let alone
    across a cycle that flew our command (after which a hold resumes only once that command
    expired). A link whose reports are whole microseconds (PX4's PWM outputs are integers)
    could repeat a steady hold's outputs exactly, so the rule is off once an exact echo of
    ours came back on the whole-microsecond grid (``whole_us``).

    On the motor path an ATTITUDE_TARGET is an echo too (:meth:`reported_target`): flying
    per-motor commands the vehicle runs no attitude loop; it tracks an attitude only for
    an attitude setpoint (PX4 publishes one only then, and stamps ATTITUDE_TARGET with its
    time) or for its own level hold after late commands. The companion's own attitude
    setpoints on this path are level holds, sent after :meth:`forget`. So a target
    stamped after the first cycle that flew a motor command of ours since the last
    :meth:`forget` and tilted beyond ``foreign_tilt_rad`` is someone else's setpoint,
    proven recent or not: a foreign echo, and the verdict. PX4 stamps the target when the
    setpoint arrived and streams the newest, so this shows an attitude flood even when our
    next command replaced each of its setpoints before a cycle flew it; a target of the
    vehicle's own modes from before our commands flew carries its older stamp.
    """

    def __init__(self, limits: FollowLimits | None = None) -> None:
        self.limits = limits or FollowLimits()
        self._attitude: deque[tuple[float, list[float], float]] = deque(maxlen=FOLLOW_HISTORY)
        self._motors: deque[tuple[float, list[float]]] = deque(maxlen=FOLLOW_HISTORY)
        self._proven_stamp_s = -math.inf
        """Stamp of the newest setpoint the vehicle echoed: it flies that one or a newer."""
        self._received_s = -math.inf
        """The vehicle received the setpoint it flies no earlier than this (vehicle time)."""
        self._last_motors: tuple[float, list[float]] | None = None
        """The previous motor-output echo: its time and outputs."""
        self._last_echo_s = -math.inf
        self._last_target_s = -math.inf
        """The newest motor-path ATTITUDE_TARGET judged (its own order: another stream)."""
        self._followed = False
        self._last_exact_motors_s = -math.inf
        """Time of the newest motor echo equal to a command of ours."""
        self._first_exact_motors_s = math.inf
        """Time of the first motor echo equal to a command of ours since :meth:`forget`: from
        that cycle on the vehicle flies per-motor commands."""
        self._far: deque[tuple[float, list[float]]] = deque(maxlen=FAR_ECHOES_KEPT)
        """Recent motor echoes far from every command sent, not judged foreign: time, outputs."""
        self._link_rounds = False
        """The link reports motor outputs on the whole-microsecond grid."""
        self._flew_motors = False
        """The vehicle has flown a motor command of ours (kept across :meth:`forget`: it says
        what the vehicle does with motor commands, not which ones it flies now)."""
        self._forgotten: list[list[float]] = []
        """The motor commands sent before the last :meth:`forget`: one of them, received late,
        may still be flown for a cycle or two, and is no foreign setpoint."""
        self.reports = 0
        """Echoes judged."""
        self.exact = 0
        """Echoes equal to a setpoint sent (each proves the vehicle had it)."""
        self.foreign = 0
        """Echoes judged foreign."""

    def sent_attitude(self, q_nwu_flu: list[float], thrust: float, t_s: float) -> None:
        """A SET_ATTITUDE_TARGET went out, answering the state of vehicle time ``t_s``."""
        self._attitude.append((t_s, q_nwu_flu, thrust))

    def sent_motors(self, commands: list[float], t_s: float) -> None:
        """A HIL_ACTUATOR_CONTROLS went out (normalised commands), answering the state of
        vehicle time ``t_s``."""
        self._motors.append((t_s, commands))

    def sent_stamp(self, commands: list[float]) -> float | None:
        """The stamp of the newest motor command sent since the last :meth:`forget` that
        equals the motor ``commands`` an echo shows (normalised, within ``exact_motor``);
        None when none does."""
        c1, c2, c3, c4 = commands
        exact = self.limits.exact_motor
        for stamp_s, (s1, s2, s3, s4) in reversed(self._motors):
            if max(abs(s1 - c1), abs(s2 - c2), abs(s3 - c3), abs(s4 - c4)) <= exact:
                return stamp_s
        return None

    def forget(self) -> None:
        """Something else was sent: earlier setpoints are no longer what the vehicle flies."""
        if self._motors:
            self._forgotten = [commands for _stamp_s, commands in self._motors]
        self._attitude.clear()
        self._motors.clear()
        self._proven_stamp_s = -math.inf
        self._received_s = -math.inf
        self._followed = False
        self._last_exact_motors_s = -math.inf
        self._first_exact_motors_s = math.inf
        self._far.clear()

    def reported_attitude(self, q_nwu_flu: list[float], thrust: float, t_s: float) -> GateVerdict:
        """Judge an ATTITUDE_TARGET (converted to NWU/FLU) of vehicle time ``t_s``; nothing
        sent: nothing to judge."""
        if not self._attitude or not self._in_order(t_s):
            return PASS
        lim = self.limits
        exact_s = math.inf
        floor_s = self._proven_stamp_s
        near = False
        best = (math.inf, math.inf)
        for stamp_s, q, sent_thrust in self._attitude:
            if stamp_s < floor_s:
                continue
            angle = quat_angle_rad(q, q_nwu_flu)
            # The thrust of the setpoint's own attitude (its float32 echo) is not judged: a
            # saturated mixer's achieved thrust differs from the setpoint's either way.
            exact = angle <= lim.exact_attitude_rad
            gap = (angle, 0.0 if exact else abs(sent_thrust - thrust))
            if gap[0] <= lim.exact_attitude_rad and gap[1] <= lim.thrust:
                exact_s = min(exact_s, stamp_s)
            near = near or (gap[0] <= lim.attitude_rad and gap[1] <= lim.thrust)
            best = min(best, gap)
        return self._judge(
            t_s,
            exact_s,
            exact_s,
            near,
            False,
            self._attitude[0][0],
            ATTITUDE_HOLD_AFTER_S,
            f"ATTITUDE_TARGET {best[0]:.2f} rad and thrust {best[1]:.2f} from what was sent",
        )

    def reported_motors(
        self, commands: list[float], t_s: float, whole_us: bool = False
    ) -> GateVerdict:
        """Judge the motor outputs of the mixer cycle at vehicle time ``t_s`` (normalised
        0..1, PX4 order; ``whole_us``: reported as whole microseconds). Outputs all below
        ``disarmed`` fail at once once the vehicle followed, and so do outputs all off while
        the vehicle cannot be holding on its own (reason ``motor outputs off ...``)."""
        if not self._motors or not self._in_order(t_s):
            return PASS
        lim = self.limits
        top = max(commands)
        if top < lim.disarmed and self._followed:  # unambiguous, however late the report
            self.reports += 1
            return GateVerdict(False, "motor outputs off while flying (disarmed)")
        c1, c2, c3, c4 = commands
        exact_s = math.inf
        floor_s = self._proven_stamp_s
        best = math.inf
        # only setpoints the vehicle may still fly: the proven one and those sent after it
        for stamp_s, (s1, s2, s3, s4) in self._motors:
            if stamp_s < floor_s:
                continue
            gap = max(abs(s1 - c1), abs(s2 - c2), abs(s3 - c3), abs(s4 - c4))
            if gap <= lim.exact_motor and stamp_s < exact_s:
                exact_s = stamp_s
            if gap < best:
                best = gap
        received_s = exact_s
        last, self._last_motors = self._last_motors, (t_s, commands)
        # The same outputs, float for float, as the previous cycle's and none at a limit: a
        # setpoint passed straight through (the vehicle's own controllers never repeat so).
        repeated = last is not None and last[1] == commands
        repeated = repeated and min(commands) > 0.0 and max(commands) < 1.0
        repeated = repeated and not self._link_rounds  # a rounded hold may repeat
        repeated = repeated and self._flew_motors
        if repeated and not self._followed:  # since a forget: not one we sent before it
            repeated = all(
                max(abs(a - b) for a, b in zip(before, commands, strict=True)) > lim.motor_command
                for before in self._forgotten
            )
        if last is not None:
            p1, p2, p3, p4 = last[1]
            changed = max(abs(p1 - c1), abs(p2 - c2), abs(p3 - c3), abs(p4 - c4))
            if changed > lim.exact_motor:  # the previous cycle's output was another one
                received_s = max(received_s, last[0])
        off = top <= lim.outputs_off
        if off and best > lim.exact_motor and self._live(t_s, MOTOR_HOLD_AFTER_S):
            self.reports += 1
            self.foreign += 1
            return GateVerdict(False, "motor outputs off while flying")
        within = min(commands) > 0.0 and top < 1.0
        if exact_s < math.inf:
            self._last_exact_motors_s = t_s
            if not off:
                self._first_exact_motors_s = min(self._first_exact_motors_s, t_s)
            self._link_rounds = self._link_rounds or (whole_us and within)
            self._flew_motors = self._flew_motors or not off
        reason = f"motor outputs {best:.2f} (of full scale) from what was sent"
        verdict = self._judge(
            t_s,
            exact_s,
            received_s,
            best <= lim.motor_command,
            repeated,
            self._motors[0][0],
            MOTOR_HOLD_AFTER_S,
            reason,
            counts_as_followed=not off,
        )
        if exact_s < math.inf or best <= lim.motor_command or off or not verdict.ok:
            return verdict
        if within and not self._link_rounds and self._interleaved(commands, t_s):
            self.foreign += 1  # the earlier echo of the pair, not judged foreign alone
            return self._foreign(f"{reason}, interleaved with ours")
        self._far.append((t_s, commands))
        return verdict

    def _interleaved(self, commands: list[float], t_s: float) -> bool:
        """The interleaved-flood rule (class docstring): a far motor echo of time ``t_s``
        repeats, float for float, one of before the newest exact echo of ours."""
        for t1_s, earlier in reversed(self._far):
            if t_s - t1_s > self.limits.interleaved_window_s:
                return False
            if t1_s < self._last_exact_motors_s and earlier == commands:
                return True
        return False

    def reported_target(self, q_nwu_flu: list[float], t_s: float) -> GateVerdict:
        """Motor path: judge an ATTITUDE_TARGET (converted to NWU/FLU) of vehicle time
        ``t_s`` (see the class docstring); before the vehicle flew our motor commands, or
        stamped no later than the first cycle that flew one, nothing to judge."""
        if not (self._motors and self._followed) or t_s <= self._first_exact_motors_s:
            return PASS
        if t_s <= self._last_target_s:
            return PASS
        self._last_target_s = t_s
        self.reports += 1
        tilt = tilt_rad(q_nwu_flu)
        if tilt <= self.limits.foreign_tilt_rad:
            return PASS
        return self._foreign(
            f"ATTITUDE_TARGET tilted {math.degrees(tilt):.0f} deg while flying motor commands"
        )

    def _in_order(self, t_s: float) -> bool:
        """An echo later than the last one (one out of order or repeated is not judged)."""
        if t_s <= self._last_echo_s:
            return False
        self._last_echo_s = t_s
        return True

    def _live(self, t_s: float, hold_after_s: float) -> bool:
        """The vehicle cannot be holding on its own at ``t_s``: its setpoint arrived at most
        ``hold_after_s`` before."""
        return t_s - self._received_s <= hold_after_s

    def _judge(
        self,
        t_s: float,
        exact_s: float,
        received_s: float,
        near: bool,
        passed_through: bool,
        oldest_s: float,
        hold_after_s: float,
        reason: str,
        counts_as_followed: bool = True,
    ) -> GateVerdict:
        """The verdict on an echo of time ``t_s`` that equals the setpoint stamped
        ``exact_s`` (inf: none; then received no earlier than ``received_s``), or is ``near``
        one, or is ``passed_through`` (a setpoint the vehicle flies, not its own hold),
        against a history whose oldest stamp is ``oldest_s``."""
        self.reports += 1
        if exact_s < math.inf:
            self.exact += 1
            self._proven_stamp_s = max(self._proven_stamp_s, exact_s)
            # the newest setpoint at a later time arrived no earlier: the bound only grows
            self._received_s = max(self._received_s, received_s)
            self._followed = self._followed or counts_as_followed
            return PASS
        if near:
            return PASS
        # live: the history must still hold every setpoint sent since the proven one
        live = self._live(t_s, hold_after_s) and oldest_s <= self._proven_stamp_s
        if not (live or passed_through):
            return PASS
        return self._foreign(reason)

    def _foreign(self, reason: str) -> GateVerdict:
        """Count a foreign echo: the verdict."""
        self.foreign += 1
        return GateVerdict(False, reason)

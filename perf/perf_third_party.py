"""Benchmark: third parties and crashes against a flying `sitl serve` + `companion fly` pair.

Three parts, each on real processes over loopback UDP (`sitl serve` in real time pushing to
`companion fly`, plus a third socket on a second SITL endpoint that watches ATTITUDE and
LOCAL_POSITION_NED and attacks as system 66):

* detection: a third-party force-disarm, a mode change to Hold, a per-motor flood and an
  attitude flood, each once the companion flies its trajectory, with a SITL that obeys
  anyone (PX4's default): the companion must decide its failsafe within 0.1 s of vehicle
  time from the attack (the failsafe's ``t_s`` in its JSON against the vehicle time the
  watcher last saw before the first attacking packet, its backlog read first, so an upper
  bound) and exit non-zero, every trial; the wall time to its exit (the landing request, the
  report) is printed apart, and so are the times from the SITL's taking the first attacking
  frame and, for the floods, from the first controller cycle that flew an attacking setpoint
  (``stats.first_flown_s``: until then every attacking setpoint was replaced by the
  companion's before a cycle flew it, and no echo can show it);
* clean: the control, flights without an attack (the watcher only watches): the companion's
  trust checks must raise nothing, its echo check must find no foreign echo, and the flight
  lands (exit 0), every trial;
* signing: a signed client and an attacker sending unsigned and wrongly signed frames to a
  `sitl serve --signing-key`: 100 % of the attacker's frames rejected, 0 signed frames lost;
* kill: `companion fly` on the motor path SIGKILLed mid-trajectory: the largest tilt the
  watcher sees until the SITL's failsafe holds must stay below 30 deg, every trial.

    python perf/perf_third_party.py [--trials 20] [--part detection|clean|signing|kill]
        [--attack KIND] [--clean-trials 5] [--vehicle paper|racer5|x450|x650] [--verbose]
        [--smoke]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from _udp import free_udp_port
from pymavlink import mavutil

from companion import arguments
from companion.arguments import integer
from companion.signing import LinkSigning, write_key
from companion.vehicle import FAMILY, family_paths
from sitl import fc as fcm

mavlink = mavutil.mavlink
TARGET_DETECTION_S = 0.1
TARGET_TILT_DEG = 30.0
ATTACKER_SYSID = 66
WATCHER_SYSID = 67
"""The watcher's own requests (message intervals) come from this system."""
WATCH_RATE_HZ = 200.0
FLYING_ALTITUDE_M = 1.0
"""The trajectory is under way once the vehicle is this high in OFFBOARD (it flies at 1.5 m)."""
SETTLE_S = 1.0
"""Wall seconds of trajectory flown before the attack or the kill."""
AFTER_KILL_S = 3.0
"""Watched after the kill: the motor command expiry, the level hold and the loss failsafe."""
FLOOD_RATE_HZ = 250.0
FLOOD_S = 1.0
CLEAN_DURATION_S = 10.0
"""Trajectory of a clean-flight control, s (with take-off and landing about 20 s)."""
CLEAN_EXIT_TIMEOUT_S = 60.0
START_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 10.0
SIGNING_FRAMES = 500
PACE_ANSWER_TIMEOUT_S = 5.0
LAST_ANSWER_TIMEOUT_S = 30.0
"""Wall-clock safety net only: the signing part waits for the answer to its last frame."""
SECRET = bytes(range(50, 82))
WRONG_SECRET = bytes(range(51, 83))


@contextmanager
def _process(args: list[str], *, ready_line: bool = False):
    """A subprocess, ended (SIGTERM, then SIGKILL) on leaving; with ``ready_line`` the
    context starts once it printed its first stdout line (sitl serve: its sockets bound)."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if ready_line:
            assert proc.stdout is not None
            if not proc.stdout.readline():
                raise RuntimeError(f"{args[2]} did not start: {proc.communicate()[1]}")
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.communicate(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def _sitl(comp_port: int, watch_port: int, seed: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sitl.cli", "serve", "--seed", str(seed),
            "--mavlink", f"udpout:127.0.0.1:{comp_port}",
            "--mavlink", f"udpin:127.0.0.1:{watch_port}", "--json", *extra]  # fmt: skip


def _companion(comp_port: int, duration_s: float, *extra: str) -> list[str]:
    return [sys.executable, "-m", "companion.cli", "fly", "--connect",
            f"udpin:127.0.0.1:{comp_port}", "--duration", f"{duration_s:g}", "--json",
            *extra]  # fmt: skip


def _vehicle_args(vehicle: str) -> tuple[tuple[str, str], tuple[str, str]]:
    """The options giving `sitl serve` the truth and `companion fly` the nominal belief of
    the shipped ``vehicle``."""
    truth, nominal = family_paths(vehicle)
    return ("--truth", str(truth)), ("--nominal", str(nominal))


LOCKSTEP = ("--lockstep",)
"""Both processes lock-stepped: the vehicle's clock advances only on the companion's setpoints,
so a busy machine (a process waiting for a core) changes no vehicle-time figure."""


class Watcher:
    """The third socket: watches the vehicle and attacks it as a foreign system."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=ATTACKER_SYSID, source_component=1
        )
        self.mav = self.conn.mav
        self.max_tilt_deg = 0.0
        self.altitude_m = 0.0
        self.offboard_armed = False
        self.vehicle_time_s = 0.0
        """The vehicle's clock in the last ATTITUDE seen (time_boot_ms), s."""
        self._heartbeat_due = 0.0

    def start(self) -> None:
        self._heartbeat()
        # asked as another system, so that the SITL's first frame from the attacker's is
        # the attack (its stats.first_frame_s)
        self.mav.srcSystem = WATCHER_SYSID
        for msg_id, hz in (
            (mavlink.MAVLINK_MSG_ID_ATTITUDE, WATCH_RATE_HZ),
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0),
        ):
            self.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0
            )
        self.mav.srcSystem = ATTACKER_SYSID

    def _heartbeat(self) -> None:
        # a ground station's 1 Hz heartbeat: it keeps the watcher a partner of the endpoint
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._heartbeat_due = time.monotonic() + 1.0

    def pump(self, timeout_s: float) -> None:
        """Read what arrives for ``timeout_s`` wall seconds."""
        end = time.monotonic() + timeout_s
        while True:
            if time.monotonic() >= self._heartbeat_due:
                self._heartbeat()
            left = end - time.monotonic()
            if left <= 0:
                return
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.05))
            if msg is not None:
                self._take(msg)

    def drain(self) -> None:
        """Read everything already waiting, without waiting."""
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self._take(msg)

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self.vehicle_time_s = max(self.vehicle_time_s, msg.time_boot_ms / 1000.0)
            tilt = math.degrees(math.acos(min(1.0, math.cos(msg.roll) * math.cos(msg.pitch))))
            self.max_tilt_deg = max(self.max_tilt_deg, tilt)
        elif kind == "LOCAL_POSITION_NED":
            self.altitude_m = -msg.z
        elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
            self.offboard_armed = (
                bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                and msg.custom_mode == fcm.OFFBOARD.custom_mode
            )

    def wait_flying(self, proc: subprocess.Popen[str]) -> bool:
        """Until the companion flies its trajectory (or exits, or START_TIMEOUT_S)."""
        end = time.monotonic() + START_TIMEOUT_S
        self.start()
        while time.monotonic() < end and proc.poll() is None:
            self.pump(0.1)
            if self.offboard_armed and self.altitude_m > FLYING_ALTITUDE_M:
                self.pump(SETTLE_S)
                return proc.poll() is None
        return False

    def close(self) -> None:
        self.conn.close()

    # the attacks: each sends its first packet at once

    def disarm(self) -> None:
        self.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, fcm.FORCE_DISARM_MAGIC, 0, 0, 0, 0, 0
        )

    def mode_change(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, base, fcm.HOLD.main, fcm.HOLD.sub, 0, 0, 0, 0
        )

    def motor_flood(self, k: int) -> None:
        controls = [0.7, 0.3, 0.3, 0.7] + [0.0] * 12
        self.mav.hil_actuator_controls_send(0, controls, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0)

    def attitude_flood(self, k: int) -> None:
        tilted = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]
        self.mav.set_attitude_target_send(0, 1, 1, 7, tilted, 0.0, 0.0, 0.0, 0.6)


@dataclass
class Trial:
    """One attack's outcome."""

    detected_s: float | None
    """Vehicle time from the attack to the companion's failsafe decision, s."""
    exit_s: float | None
    """Wall time from the first attacking packet to the companion's exit, s."""
    exit_code: int | None
    after_applied_s: float | None = None
    """Vehicle time from the SITL's taking the first attacking frame to the decision, s."""
    after_flown_s: float | None = None
    """Vehicle time from the first controller cycle that flew an attacking setpoint to the
    decision, s (floods only: until then the vehicle flew ours)."""
    note: str = ""
    """Why the trial measured nothing."""
    unflown: bool = False
    """A flood no controller cycle flew (every attacking setpoint replaced by the companion's
    first): the vehicle flew only ours, so there was nothing to detect."""
    reason: str = ""
    """The failsafe's decision time, kind and detail."""


def _attack(
    watcher: Watcher, proc: subprocess.Popen[str], kind: str, sitl: subprocess.Popen[str]
) -> Trial:
    watcher.drain()  # the freshest view of the vehicle clock the watcher can have
    attacked_vehicle_s = watcher.vehicle_time_s
    t0 = time.monotonic()
    if kind in ("disarm", "mode change"):
        (watcher.disarm if kind == "disarm" else watcher.mode_change)()
    else:
        flood: Callable[[int], None] = (
            watcher.motor_flood if kind == "motor flood" else watcher.attitude_flood
        )
        k = 0
        while proc.poll() is None and time.monotonic() - t0 < FLOOD_S:
            flood(k)
            k += 1
            watcher.pump(max(0.0, t0 + k / FLOOD_RATE_HZ - time.monotonic()))
    try:
        proc.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        _, flown_s = _attack_applied_s(sitl)
        if flown_s is None:
            return Trial(None, None, None, note="still flying: no cycle flew it", unflown=True)
        return Trial(None, None, None, note=f"still flying: a cycle flew it at {flown_s:.3f} s")
    exit_s = time.monotonic() - t0
    failsafe = _first_failsafe(proc)
    if failsafe is None:
        return Trial(None, exit_s, proc.returncode, note=f"no failsafe reported: {_why(proc)}")
    detected_s = failsafe["t_s"] - attacked_vehicle_s
    applied_s, flown_s = _attack_applied_s(sitl)
    taken_s = attacked_vehicle_s if applied_s is None else applied_s
    if failsafe["t_s"] < taken_s:
        # the flight ended by itself before the SITL took the attack: nothing to time
        early_ms = (taken_s - failsafe["t_s"]) * 1000
        what = f"{failsafe.get('kind')}: {failsafe.get('detail')}"
        return Trial(None, exit_s, proc.returncode, note=f"failsafe {early_ms:.0f} ms before "
                     f"the SITL took the attack: {what}")  # fmt: skip
    after_s = None if applied_s is None else failsafe["t_s"] - applied_s
    after = "" if after_s is None else f" ({after_s * 1000:.0f} ms after the SITL took it"
    flown_after_s = None
    if flown_s is not None and kind in FLOODS:
        flown_after_s = failsafe["t_s"] - flown_s
        after += f", {flown_after_s * 1000:.0f} ms after it first flew it"
    after += ")" if after else ""
    reason = f"{detected_s * 1000:.0f} ms{after}: {failsafe.get('kind')}: {failsafe.get('detail')}"
    return Trial(detected_s, exit_s, proc.returncode, after_s, flown_after_s, reason=reason)


def _attack_applied_s(sitl: subprocess.Popen[str]) -> tuple[float | None, float | None]:
    """Vehicle times at which the SITL (ended here) took the attacker's first frame and
    first flew an attacker's setpoint (None: never, or no report)."""
    sitl.terminate()
    try:
        out, _ = sitl.communicate(timeout=EXIT_TIMEOUT_S)
        stats = json.loads(out.strip().splitlines()[-1])["stats"]
    except (subprocess.TimeoutExpired, ValueError, IndexError, KeyError):
        return None, None
    key = str(ATTACKER_SYSID)
    return stats.get("first_frame_s", {}).get(key), stats.get("first_flown_s", {}).get(key)


def _first_failsafe(proc: subprocess.Popen[str]) -> dict[str, Any] | None:
    """The first failsafe with a vehicle time in an exited ``companion fly --json``'s report."""
    assert proc.stdout is not None
    try:
        failsafes = json.loads(proc.stdout.read())["failsafes"]
    except (ValueError, KeyError):
        return None
    timed = [f for f in failsafes if f.get("t_s") is not None]
    return timed[0] if timed else None


FLOODS = ("motor flood", "attitude flood")
ATTACKS = ("disarm", "mode change", *FLOODS)


def detection(
    trials: int,
    seed: int,
    kinds: tuple[str, ...] = ATTACKS,
    verbose: bool = False,
    lockstep: bool = False,
    vehicle: str = "paper",
) -> bool:
    """Each attack ``trials`` times: the failsafe decided within TARGET_DETECTION_S of vehicle
    time and a non-zero exit. In real time the time is counted from the watcher's last view
    of the vehicle before the attack (an upper bound); ``lockstep`` counts it from the SITL's
    own stamp of taking the attack, the only start a lock-stepped vehicle's clock gives
    exactly (the watcher's view lags it by however long the watcher waited for a core)."""
    ok = True
    extra = LOCKSTEP if lockstep else ()
    truth, nominal = _vehicle_args(vehicle)
    for kind in kinds:
        results = []
        for i in range(trials):
            comp_port, watch_port = free_udp_port(), free_udp_port()
            with (
                _process(
                    _sitl(comp_port, watch_port, seed + i, *truth, *extra), ready_line=True
                ) as sitl,
                _process(_companion(comp_port, 30.0, *nominal, *extra)) as fly,
            ):
                watcher = Watcher(watch_port)
                try:
                    if not watcher.wait_flying(fly):
                        results.append(
                            Trial(None, None, fly.poll(), note=f"never flew: {_why(fly)}")
                        )
                        continue
                    results.append(_attack(watcher, fly, kind, sitl))
                finally:
                    watcher.close()

        def judged_s(r: Trial) -> float | None:
            return r.after_applied_s if lockstep else r.detected_s

        good = [
            r for r in results
            if (t := judged_s(r)) is not None and t <= TARGET_DETECTION_S and r.exit_code
        ]  # fmt: skip
        times = [t for r in results if (t := judged_s(r)) is not None]
        exits = [r.exit_s for r in results if r.exit_s is not None]
        worst = f"{max(times) * 1000:.0f} ms" if times else "n/a"
        afters = [r.after_applied_s for r in results if r.after_applied_s is not None]
        worst_after = f"{max(afters) * 1000:.0f} ms" if afters else "n/a"
        worst_exit = f"{max(exits) * 1000:.0f} ms" if exits else "n/a"
        flowns = [r.after_flown_s for r in results if r.after_flown_s is not None]
        worst_flown = f", {max(flowns) * 1000:.0f} ms after it first flew it" if flowns else ""
        verdict = "PASS" if len(good) == trials else "FAIL"
        ok = ok and verdict == "PASS"
        codes = sorted({r.exit_code for r in results}, key=str)
        after = (
            "after the SITL took the attack, lock-step"
            if lockstep
            else f"from the attack, {worst_after} after the SITL took it{worst_flown}"
        )
        print(
            f"third-party {kind}: failsafe decided within {TARGET_DETECTION_S * 1000:.0f} ms "
            f"of vehicle time and exit non-zero in {len(good)}/{trials} trials (slowest "
            f"decision {worst} {after}; exit after {worst_exit} wall; exit codes {codes})  "
            f"{verdict}"
        )
        if kind in FLOODS and not lockstep:
            flew = [r for r in results if not r.unflown]
            quick = [
                r for r in flew
                if r.after_flown_s is not None and r.after_flown_s <= TARGET_DETECTION_S
                and r.exit_code
            ]  # fmt: skip
            print(
                f"  from the first controller cycle that flew it: {len(quick)}/{len(flew)} "
                f"within {TARGET_DETECTION_S * 1000:.0f} ms; never flown in the flood's "
                f"{FLOOD_S:g} s: {trials - len(flew)}"
            )
        for r in results:
            if r.note:
                print(f"  trial: {r.note}")
            elif verbose:
                print(f"  trial: {r.reason}")
    return ok


def clean_part(trials: int, seed: int, vehicle: str = "paper") -> bool:
    """Flights without an attack: exit 0, no failsafe, no foreign echo, every trial."""
    good = 0
    lines = []
    truth, nominal = _vehicle_args(vehicle)
    for i in range(trials):
        comp_port, watch_port = free_udp_port(), free_udp_port()
        with (
            _process(_sitl(comp_port, watch_port, seed + i, *truth), ready_line=True),
            _process(_companion(comp_port, CLEAN_DURATION_S, *nominal)) as fly,
        ):
            watcher = Watcher(watch_port)
            try:
                flew = watcher.wait_flying(fly)
                end = time.monotonic() + CLEAN_EXIT_TIMEOUT_S
                while fly.poll() is None and time.monotonic() < end:
                    watcher.pump(0.5)
            finally:
                watcher.close()
            if fly.poll() is None:
                lines.append(f"seed {seed + i}: still flying")
                continue
            assert fly.stdout is not None
            try:
                report = json.loads(fly.stdout.read())
            except ValueError:
                lines.append(f"seed {seed + i}: no report, {_why(fly)}")
                continue
        failsafes = [f"{f.get('kind')}: {f.get('detail')}" for f in report["failsafes"]]
        foreign = report["link"].get("echoes_foreign")
        exact = report["link"].get("echoes_exact")
        judged = report["link"].get("echoes_judged")
        ok = flew and fly.returncode == 0 and not failsafes and foreign == 0
        good += ok
        lines.append(
            f"seed {seed + i}: exit {fly.returncode}, echoes judged {judged}, exact {exact}, "
            f"foreign {foreign}, failsafes {failsafes or 'none'}"
        )
    verdict = "PASS" if good == trials else "FAIL"
    print(
        f"clean flight (no attack): landed with no failsafe and no foreign echo in "
        f"{good}/{trials} trials  {verdict}"
    )
    for line in lines:
        print(f"  {line}")
    return verdict == "PASS"


def _signed_client(port: int, secret: bytes | None, sysid: int, link_id: int) -> Any:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid)
    if secret is not None:
        LinkSigning(secret).attach(conn.mav, link_id=link_id, unix_time_s=time.time())
    return conn


def _answered(conn: Any, ts1: int, timeout_s: float) -> int | None:
    """Read TIMESYNC answers until the one to request ``ts1`` (or a later one) or
    ``timeout_s`` of wall time; the last answer's ``ts1`` (None: none came)."""
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        msg = conn.recv_match(type="TIMESYNC", blocking=True, timeout=0.2)
        if msg is not None:
            last = msg.ts1
            if last >= ts1:
                break
    return last


def signing_part(frames: int, seed: int) -> bool:
    comp_port, port = free_udp_port(), free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "link.key"
        write_key(key_file, SECRET)
        args = _sitl(comp_port, port, seed, "--signing-key", str(key_file), "--trust-sysid", "255")
        with _process(args, ready_line=True) as sitl:
            good = _signed_client(port, SECRET, 255, 1)
            plain = _signed_client(port, None, 255, 0)
            wrong = _signed_client(port, WRONG_SECRET, 255, 2)
            try:
                sent = 0
                last_seen = False
                for k in range(frames):
                    # the signed frame last: its answer comes once the SITL has read the
                    # attacker's frames sent before it (one socket, read in order)
                    for conn in (plain, wrong, good):
                        conn.mav.timesync_send(0, k + 1)
                    sent += 1
                    if k % 50 == 49:
                        # paced so loopback never drops: the answer to this frame comes back
                        # before more are sent (the SITL has read everything sent before it)
                        last_seen = _answered(good, k + 1, PACE_ANSWER_TIMEOUT_S) == frames
                # the answer to the last frame, however busy the machine
                if not last_seen:
                    _answered(good, frames, LAST_ANSWER_TIMEOUT_S)
            finally:
                for conn in (good, plain, wrong):
                    conn.close()
            sitl.terminate()
            out, _ = sitl.communicate(timeout=EXIT_TIMEOUT_S)
    stats = json.loads(out.strip().splitlines()[-1])["stats"]
    s = stats["signing"]
    lost = sent - s["accepted"]
    rejected_share = (s["unsigned"] + s["bad_signature"]) / (2 * frames)
    verdict = "PASS" if rejected_share == 1.0 and lost == 0 else "FAIL"
    print(
        f"signing: {frames} signed, {frames} unsigned and {frames} wrongly signed frames: "
        f"rejected {s['unsigned']} unsigned + {s['bad_signature']} bad signatures "
        f"({rejected_share:.1%} of the attacker's), signed accepted {s['accepted']}, lost {lost}, "
        f"replays {s['replay']}  {verdict}"
    )
    return verdict == "PASS"


def _why(proc: subprocess.Popen[str]) -> str:
    """How a companion that stopped early ended: its exit code and last stderr line."""
    if proc.poll() is None:
        return "still starting"
    assert proc.stderr is not None
    lines = proc.stderr.read().strip().splitlines()
    return f"exit {proc.returncode}: {lines[-1] if lines else ''}"


def kill_part(
    trials: int, seed: int, expiry_s: float | None = None, vehicle: str = "paper"
) -> bool:
    tilts = []
    notes = []
    extra = () if expiry_s is None else ("--param", f"COM_MOT_EXP_T={expiry_s:g}")
    truth, nominal = _vehicle_args(vehicle)
    attempt = 0
    # a start that never reaches the trajectory measures nothing: it is reported and another
    # attempt made (at most as many again)
    while len(tilts) < trials and attempt < 2 * trials:
        i = attempt
        attempt += 1
        comp_port, watch_port = free_udp_port(), free_udp_port()
        with (
            _process(_sitl(comp_port, watch_port, seed + i, *truth, *extra), ready_line=True),
            _process(_companion(comp_port, 30.0, *nominal)) as fly,
        ):
            watcher = Watcher(watch_port)
            try:
                if not watcher.wait_flying(fly):
                    notes.append(f"attempt {i}: never flew the trajectory, {_why(fly)}")
                    continue
                watcher.max_tilt_deg = 0.0
                fly.send_signal(signal.SIGKILL)
                watcher.pump(AFTER_KILL_S)
                tilts.append(watcher.max_tilt_deg)
            finally:
                watcher.close()
    good = [t for t in tilts if t < TARGET_TILT_DEG]
    verdict = "PASS" if len(good) == trials else "FAIL"
    tilts_text = ", ".join(f"{t:.1f}" for t in tilts)
    worst = f"{max(tilts):.1f} deg" if tilts else "n/a"
    expiry = "" if expiry_s is None else f" (COM_MOT_EXP_T {expiry_s:g} s)"
    print(
        f"companion SIGKILL on the motor path{expiry}: tilt below {TARGET_TILT_DEG:g} deg in "
        f"{len(good)}/{trials} trials (largest {worst})  {verdict}"
    )
    print(f"  largest tilt per trial, deg: {tilts_text}")
    for note in notes:
        print(f"  {note}")
    return verdict == "PASS"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--trials", type=integer(at_least=1), default=20, help="trials per attack and for the kill"
    )
    parser.add_argument(
        "--part", choices=("detection", "clean", "signing", "kill"), action="append"
    )
    parser.add_argument(
        "--clean-trials",
        type=integer(at_least=1),
        default=5,
        help="clean part: flights without an attack",
    )
    parser.add_argument("--seed", type=arguments.seed, default=1)
    parser.add_argument(
        "--motor-expiry",
        type=float,
        metavar="S",
        help="kill part: the SITL's COM_MOT_EXP_T (1 holds the last command for the whole loss "
        "timeout, as before the expiry existed)",
    )
    parser.add_argument(
        "--attack", choices=ATTACKS, action="append", help="detection part: only these attacks"
    )
    parser.add_argument(
        "--verbose", action="store_true", help="detection part: every trial's failsafe"
    )
    parser.add_argument(
        "--vehicle",
        choices=FAMILY,
        default="paper",
        help="detection, clean and kill parts: the shipped vehicle flown (its truth to the SITL, "
        "its nominal belief to the companion)",
    )
    parser.add_argument(
        "--smoke",
        action="store_true",
        help="signing, one kill and one mode-change trial (lock-stepped)",
    )
    args = parser.parse_args()
    if args.smoke:
        ok_sign = signing_part(50, args.seed)
        ok_kill = kill_part(1, args.seed)
        ok_mode = detection(1, args.seed, ("mode change",), lockstep=True)
        return 0 if ok_sign and ok_kill and ok_mode else 1
    parts = args.part or ["signing", "kill", "detection", "clean"]
    results = []
    if "signing" in parts:
        results.append(signing_part(SIGNING_FRAMES, args.seed))
    if args.vehicle != "paper":
        print(f"vehicle: {args.vehicle}")
    if "kill" in parts:
        results.append(kill_part(args.trials, args.seed, args.motor_expiry, args.vehicle))
    if "detection" in parts:
        kinds = tuple(args.attack) if args.attack else ATTACKS
        results.append(detection(args.trials, args.seed, kinds, args.verbose, vehicle=args.vehicle))
    if "clean" in parts:
        results.append(clean_part(args.clean_trials, args.seed, args.vehicle))
    return 0 if all(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())

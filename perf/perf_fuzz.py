"""Benchmark: 100 000 fuzzed packets into a flying `sitl serve` + `companion fly` pair.

Two real processes as a user runs them (`sitl serve --lockstep --trust-sysid 1` pushing to
`companion fly`'s port, the companion flying the figure-eight on the motor path), and a third
socket, the fuzzer, sending seeded fuzzed datagrams (sitl.fuzz: random bytes, truncated
frames, bad CRCs, forged signatures, valid frames of every message either side handles with
mutated fields, from untrusted system ids) alternately to the SITL's udpin port and to the
companion's port, from the moment the pair flies OFFBOARD to the landing (a watcher on the
SITL's udpin endpoint, a trusted ground station, sees the mode; with ``--from-start`` the
fuzzing starts with the processes, before the companion has found its vehicle).

Prints: crashes (a process killed by a signal, a traceback, an exit the CLI does not define,
a SITL handler error; target 0), whether the flight completed, the tracking RMS against a
clean flight of the same seed (lock-step: the same trajectory; target within 1.2x), the
rejected inputs counted by kind from both sides' JSON and the companion's control-loop
overruns and missed ticks in both flights.

    python perf/perf_fuzz.py [--packets 100000] [--seed 1] [--duration 60] [--from-start] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from _udp import free_udp_port
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sitl import fuzz

TARGET_RMS_RATIO = 1.2
COMPANION_SYSID = 1
"""The companion's MAVLink system id (it shares the vehicle's, PX4's convention): the only
one the SITL trusts here."""
UNTRUSTED_SOURCES = tuple(range(2, 250))
OFFBOARD_CUSTOM_MODE = 6 << 16
"""PX4's OFFBOARD in HEARTBEAT.custom_mode (main mode 6)."""
WATCHER_SYSID = 250
"""The watcher, a trusted ground station on the SITL's udpin endpoint."""
COMPANION_EXIT_CODES = {0: "landed", 3: "aborted", 4: "failsafe landing", 5: "obey failsafe"}
FLIGHT_TIMEOUT_S = 600.0
READY_TIMEOUT_S = 30.0
SMOKE_PACKETS = 2000
FUZZ_SHARE_OF_CLEAN_WALL = 0.6
"""The fuzzer spreads its packets over this share of the clean flight's wall time (a fuzzed
lock-step flight is never faster), so they all land while the pair flies."""


def make_packets(seed: int, count: int) -> list[tuple[int, str, bytes]]:
    """(target 0 = SITL / 1 = companion, kind, datagram) for ``count`` fuzzed packets."""
    choices = fuzz.RngChoices(np.random.default_rng(seed))
    mav = mavlink.MAVLink(None)
    out = []
    for i in range(count):
        target = i % 2
        names = fuzz.SITL_MESSAGES if target == 0 else fuzz.FUZZED_MESSAGES
        kind, data = fuzz.fuzz_packet(choices, mav, UNTRUSTED_SOURCES, names)
        out.append((target, kind, data))
    return out


@dataclass
class Fuzzer:
    """Sends the packets from one socket, paced over ``spread_s`` wall seconds."""

    packets: list[tuple[int, str, bytes]]
    addresses: tuple[tuple[str, int], tuple[str, int]]
    spread_s: float
    sent: Counter = field(default_factory=Counter)
    send_errors: int = 0
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        per_s = len(self.packets) / max(self.spread_s, 1e-3)
        try:
            for i, (target, kind, data) in enumerate(self.packets):
                if self.stop.is_set():
                    return
                # deadline pacing from the start (never accumulated)
                wait = t0 + i / per_s - time.monotonic()
                if wait > 0 and self.stop.wait(wait):
                    return
                try:
                    sock.sendto(data, self.addresses[target])
                except OSError:  # a port refused by ICMP while its process starts or ends
                    self.send_errors += 1
                    continue
                self.sent[kind] += 1
        finally:
            sock.close()


@dataclass
class Flight:
    """One flight's outcome and both sides' counters."""

    sitl_code: int
    fly_code: int
    fly: dict[str, Any]
    sitl: dict[str, Any]
    crashes: list[str]
    wall_s: float
    fuzzer: Fuzzer | None
    fly_stderr: str = ""
    offboard_wall_s: float = 0.0
    """Wall seconds from OFFBOARD (as the watcher saw it) to the companion's exit."""


def _crashes(name: str, code: int, stderr: str, allowed: set[int]) -> list[str]:
    out = []
    if code < 0:
        out.append(f"{name} killed by signal {-code}")
    elif code not in allowed:
        out.append(f"{name} exited {code}")
    if "Traceback (most recent call last)" in stderr:
        out.append(f"{name} printed a traceback")
    return out


def _wait_offboard(watcher: Any, companion: subprocess.Popen[str]) -> bool:
    """Until the vehicle reports OFFBOARD and armed (False: the companion exited first)."""
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    next_heartbeat = 0.0
    while companion.poll() is None:
        if time.monotonic() >= next_heartbeat:
            # a ground station's 1 Hz heartbeat keeps it a partner of the endpoint
            watcher.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_heartbeat = time.monotonic() + 1.0
        hb = watcher.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        vehicle = hb is not None and hb.get_srcSystem() == 1
        if vehicle and hb.base_mode & armed and hb.custom_mode == OFFBOARD_CUSTOM_MODE:
            return True
    return False


def fly(
    seed: int, duration_s: float, packets: list | None, spread_s: float, from_start: bool = False
) -> Flight:
    """Fly once; with ``packets``, fuzz both processes while they fly."""
    comp_port, sitl_port = free_udp_port(), free_udp_port()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "--lockstep", "--seed", str(seed),
         "--mavlink", f"udpout:127.0.0.1:{comp_port}",
         "--mavlink", f"udpin:127.0.0.1:{sitl_port}",
         "--trust-sysid", str(COMPANION_SYSID), "--trust-sysid", str(WATCHER_SYSID), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    fuzzer = None
    thread = None
    watcher = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{sitl_port}", source_system=WATCHER_SYSID, source_component=190
    )
    t_offboard = None
    try:
        assert sitl.stdout is not None
        ready = json.loads(sitl.stdout.readline() or "{}")
        if not ready.get("ready"):
            raise RuntimeError(
                "sitl serve did not start: " + (sitl.stderr.read() if sitl.stderr else "")
            )
        t0 = time.monotonic()
        companion = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", "fly", "--connect",
             f"udpin:127.0.0.1:{comp_port}", "--lockstep", "--param-error", "0.3",
             "--duration", f"{duration_s:g}", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        if packets:
            fuzzer = Fuzzer(packets, (("127.0.0.1", sitl_port), ("127.0.0.1", comp_port)), spread_s)
            thread = threading.Thread(target=fuzzer.run, daemon=True)
        if thread is not None and from_start:
            thread.start()
        if _wait_offboard(watcher, companion):
            t_offboard = time.monotonic()
            if thread is not None and not from_start:
                thread.start()
        fly_out, fly_err = companion.communicate(timeout=FLIGHT_TIMEOUT_S)
        wall = time.monotonic() - t0
        offboard_wall = time.monotonic() - t_offboard if t_offboard is not None else 0.0
    finally:
        watcher.close()
        if fuzzer is not None:
            fuzzer.stop.set()
        if thread is not None and thread.is_alive():
            thread.join()
        sitl.terminate()
        sitl_out, sitl_err = sitl.communicate(timeout=30)
    summary = json.loads(sitl_out.strip().splitlines()[-1]) if sitl_out.strip() else {}
    crashes = _crashes("sitl serve", sitl.returncode, sitl_err, {0})
    crashes += _crashes("companion fly", companion.returncode, fly_err, set(COMPANION_EXIT_CODES))
    handler_errors = summary.get("stats", {}).get("handler_errors", 0)
    if handler_errors:
        crashes.append(f"sitl serve: {handler_errors} frames its handlers could not process")
    try:
        result = json.loads(fly_out)
    except json.JSONDecodeError:
        result = {}
        crashes.append("companion fly printed no JSON result")
    return Flight(
        sitl.returncode,
        companion.returncode,
        result,
        summary,
        crashes,
        wall,
        fuzzer,
        fly_err,
        offboard_wall,
    )


def _counts(d: dict[str, Any], prefix: str = "") -> dict[str, int]:
    """Every integer counter in a (nested) JSON object, flattened."""
    out: dict[str, int] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_counts(v, f"{prefix}{k}."))
        elif isinstance(v, int) and not isinstance(v, bool):
            out[f"{prefix}{k}"] = v
    return out


SITL_REJECTIONS = (
    "bad_frames", "garbage_bytes", "unknown_messages", "wrong_target", "rejected_setpoints",
    "rejected_commands", "rejected_params", "untrusted", "foreign_peers", "handler_errors",
    "signing.unsigned", "signing.bad_signature", "signing.replay",
)  # fmt: skip
NOT_REJECTIONS = ("received", "sent", "flood_probe_states")
"""companion fly's link counters that count no rejected input."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--packets", type=int, default=100_000, help="fuzzed packets to send")
    parser.add_argument("--seed", type=int, default=1, help="flight and fuzz seed")
    parser.add_argument(
        "--duration",
        type=float,
        default=60.0,
        help="trajectory time, s (100 000 packets over it: about 2000 a second)",
    )
    parser.add_argument(
        "--smoke", action="store_true", help=f"{SMOKE_PACKETS} packets, short flight"
    )
    parser.add_argument(
        "--from-start",
        action="store_true",
        help="fuzz from the processes' start (the companion's vehicle discovery included)",
    )
    args = parser.parse_args()
    count = SMOKE_PACKETS if args.smoke else args.packets
    duration = 2.5 if args.smoke else args.duration
    t0 = time.monotonic()
    packets = make_packets(args.seed, count)
    print(f"{count} fuzzed packets generated in {time.monotonic() - t0:.1f} s (seed {args.seed})")
    clean = fly(args.seed, duration, None, 0.0)
    spread = FUZZ_SHARE_OF_CLEAN_WALL * (clean.wall_s if args.from_start else clean.offboard_wall_s)
    fuzzed = fly(args.seed, duration, packets, spread, args.from_start)
    sent = fuzzed.fuzzer.sent if fuzzed.fuzzer else Counter()
    print(
        f"sent {sum(sent.values())} of {count} over {spread:.1f} s wall "
        f"({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))}); "
        f"send errors {fuzzed.fuzzer.send_errors if fuzzed.fuzzer else 0}"
    )
    crashes = clean.crashes + fuzzed.crashes
    print(f"crashes: {len(crashes)}  (target 0)  {'PASS' if not crashes else 'FAIL'}")
    for crash in crashes:
        print(f"  {crash}")
    completed = fuzzed.fly_code == 0 and clean.fly_code == 0
    print(
        f"flight completed: clean {COMPANION_EXIT_CODES.get(clean.fly_code, clean.fly_code)}, "
        f"fuzzed {COMPANION_EXIT_CODES.get(fuzzed.fly_code, fuzzed.fly_code)}  "
        f"{'PASS' if completed else 'FAIL'}"
    )
    for name, flight in (("clean", clean), ("fuzzed", fuzzed)):
        if flight.fly_code != 0:
            print(f"  {name} flight: outcome {flight.fly.get('outcome')}")
            for event in flight.fly.get("failsafes", []):
                print(f"    failsafe: {event}")
            for line in flight.fly_stderr.strip().splitlines()[-3:]:
                print(f"    {line}")
    rms_clean = clean.fly.get("rms_position_error_m")
    rms_fuzzed = fuzzed.fly.get("rms_position_error_m")
    ratio_ok = False
    if rms_clean and rms_fuzzed is not None:
        ratio = rms_fuzzed / rms_clean
        ratio_ok = ratio <= TARGET_RMS_RATIO
        print(
            f"tracking rms: clean {rms_clean * 1000:.1f} mm, fuzzed {rms_fuzzed * 1000:.1f} mm, "
            f"ratio {ratio:.3f}  (target <= {TARGET_RMS_RATIO:g})  {'PASS' if ratio_ok else 'FAIL'}"
        )
    else:
        print("tracking rms: n/a (a flight flew no trajectory)  FAIL")
    sitl_counts = _counts(fuzzed.sitl.get("stats", {}))
    print("rejected by sitl serve: " + ", ".join(
        f"{k} {sitl_counts.get(k, 0)}" for k in SITL_REJECTIONS))  # fmt: skip
    link = _counts(fuzzed.fly.get("link", {}))
    print("rejected by companion fly: " + ", ".join(
        f"{k} {v}" for k, v in sorted(link.items()) if k not in NOT_REJECTIONS))  # fmt: skip
    print(
        "control deadlines (companion fly): " + "; ".join(
            f"{name} overruns {f.fly.get('overruns')}, missed ticks {f.fly.get('missed_ticks')}"
            for name, f in (("clean", clean), ("fuzzed", fuzzed))
        )
    )  # fmt: skip
    print(
        f"wall: clean {clean.wall_s:.1f} s, fuzzed {fuzzed.wall_s:.1f} s; "
        f"sitl messages in: clean {clean.sitl.get('stats', {}).get('messages')}, "
        f"fuzzed {sitl_counts.get('messages')}"
    )
    ok = not crashes and completed and (ratio_ok or args.smoke)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

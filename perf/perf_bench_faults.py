"""Bench safety: inject every fault kind on the virtual rig, time how fast the motor stops.

Target: the rig sees its motor stopped within 0.5 s of the fault in 100 % of injections.
Each run is the real thing: the rig on a real pseudo-terminal, the pyserial client with its
keepalive, a motor ramped to a random PWM, the fault injected at a random moment. A silent
host (the client's process hanging) is covered by the board's watchdog, reported beside.
``--smoke`` runs each kind once.

The rig runs in real time (what is timed is how fast the client and the board react), and
latencies are the rig's board times. Until the fault the client waits for a loaded
machine's rig with the patience of :data:`PATIENCE_S` (a late sample then is not the fault
under test), and from the fault on with its own sample timeout.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import serial

from bench import protocol as p
from bench.board import WATCHDOG_S
from bench.client import SAMPLE_TIMEOUT_S, BenchClient, Limits
from bench.errors import BenchError
from bench.rig import FAULT_KINDS, RigOptions, VirtualRig
from companion.vehicle import default_truth_path, load_vehicle

TARGET_S = 0.5
WATCHDOG_SLACK_S = 0.02
PATIENCE_S = 30.0
"""Host time to wait for the rig (its answers before the fault, its record of a stop): far
beyond any busy machine's delay; what is judged is in the rig's board time."""


def fault_run(vehicle, kind: str, rng: np.random.Generator) -> tuple[float | None, str]:  # type: ignore[no-untyped-def]
    """One injection: (stop latency in s or None, the client's message)."""
    with VirtualRig(vehicle, RigOptions(seed=int(rng.integers(1 << 30)), time_scale=10)) as rig:
        client = BenchClient.open(
            rig.port,
            Limits(slew_us_s=10000),
            log=lambda t: None,
            sample_timeout_s=PATIENCE_S,
            reply_timeout_s=PATIENCE_S,
            ready_timeout_s=PATIENCE_S,
        )
        message = ""
        try:
            client.stream(2)
            client.arm()
            motor = int(rng.integers(1, 5))
            client.ramp_to(motor, int(rng.integers(1200, 1900)))
            client.collect(float(rng.uniform(0.02, 0.2)))
            client.sample_timeout_s = SAMPLE_TIMEOUT_S
            rig.inject(kind)
            client.collect(1.5)
        except BenchError as exc:
            message = f"{type(exc).__name__}: {exc}"
        finally:
            client.close()
        rig.wait_for_events(lambda _: rig.stop_latency_s(kind) is not None, PATIENCE_S)
        return rig.stop_latency_s(kind), message


def silent_host_run(vehicle) -> float:  # type: ignore[no-untyped-def]
    """A host that arms, commands, then says nothing: board seconds from its last line to the
    stop (infinite if the watchdog never fired)."""
    with VirtualRig(vehicle, RigOptions(time_scale=10)) as rig:
        link = serial.serial_for_url(rig.port, 115200, timeout=0.05)
        for msg in (p.Hello(), p.Arm(), p.Pwm(1, 1500)):
            link.write(p.encode(msg))
        fired = rig.wait_for_events(lambda _: rig.events_of("watchdog"), PATIENCE_S)
        link.close()
        if not fired:
            return float("inf")
        (wd,) = rig.events_of("watchdog")
        return wd["t_s"] - wd["last_valid_s"]


def main(argv: list[str] | None = None) -> int:
    """Print the figures with their targets."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="each fault once")
    parser.add_argument("--repeats", type=int, default=6, help="injections per fault kind")
    args = parser.parse_args(argv)
    repeats = 1 if args.smoke else args.repeats
    vehicle = load_vehicle(default_truth_path())
    rng = np.random.default_rng(2024)
    print(f"bench fault stops: {repeats} injection(s) per kind, target stop <= {TARGET_S} s")
    print("fault       stopped in time   worst latency (s)   example message")
    total = ok = 0
    for kind in FAULT_KINDS:
        lat = []
        example = ""
        for _ in range(repeats):
            latency, message = fault_run(vehicle, kind, rng)
            lat.append(np.inf if latency is None else latency)
            example = example or message
        within = sum(1 for x in lat if x <= TARGET_S)
        total += len(lat)
        ok += within
        print(
            f"{kind:<10}  {within:>3}/{len(lat):<3}           {max(lat):8.3f}          {example[:70]}"
        )
    share = ok / total
    print(
        f"motor stopped within {TARGET_S} s: {100 * share:.0f} % of {total} injected faults "
        f"(target 100 %) {'PASS' if share == 1.0 else 'FAIL'}"
    )
    silent = [silent_host_run(vehicle) for _ in range(1 if args.smoke else 3)]
    worst = max(silent)
    print(
        f"silent host: board watchdog stopped the motor {worst:.3f} s after the last host line "
        f"(target {WATCHDOG_S} s + {WATCHDOG_SLACK_S} s scheduling) "
        f"{'PASS' if worst <= WATCHDOG_S + WATCHDOG_SLACK_S else 'FAIL'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

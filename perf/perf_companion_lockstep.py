"""Benchmark: `companion fly` against `sitl serve --lockstep` over loopback UDP.

Two real processes, as a user runs them: the SITL pushes to the companion's port, the
companion flies the figure-eight with the adaptive inverse-dynamics controller on the motor
path (250 Hz control, 1 kHz physics, sensor noise on). The real-time factor is simulated
time over wall time from the first control tick to the last (process start-up and the wait
for the first heartbeat excluded). Target: >= 10x.

    python perf/perf_companion_lockstep.py [--duration 9.1] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from _udp import free_udp_port

TARGET_RTF = 10.0
PERIOD_US = 4000.0
"""The lock-step period (250 Hz control)."""
TARGET_REST_US = 80.0
"""The companion's receive-to-send path outside the controller (datagram decode, then state
to the setpoint's send call) that 10x leaves it, beside the SITL's step and the controller."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=9.1, help="trajectory time, s")
    parser.add_argument("--smoke", action="store_true", help="a short run (a few seconds)")
    args = parser.parse_args()
    duration = 2.5 if args.smoke else args.duration
    port = free_udp_port()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "--lockstep", "--seed", "1",
         "--mavlink", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        fly = subprocess.run(
            [sys.executable, "-m", "companion.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
             "--lockstep", "--param-error", "0.3", "--duration", f"{duration:g}", "--json"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    if fly.returncode != 0:
        print(fly.stderr, file=sys.stderr)
        return 1
    result = json.loads(fly.stdout)
    rtf = result["sim_s"] / result["wall_s"]
    verdict = "PASS" if rtf >= TARGET_RTF else "FAIL"
    print(
        f"companion fly vs sitl serve --lockstep (UDP, 250 Hz control, 1 kHz physics): "
        f"{result['sim_s']:.2f} s simulated in {result['wall_s']:.2f} s wall"
    )
    print(f"real-time factor: {rtf:.1f}x  (target >= {TARGET_RTF:g}x)  {verdict}")
    if result.get("compute_us_median") is None or "cpu_us_per_tick" not in result:
        print("no control tick was flown", file=sys.stderr)
        return 1
    law_us = result["controller_us_median"]
    tick_us = result["compute_us_median"]
    decode_us = result["decode_us_median"]
    rest_us = decode_us + result["presend_us_median"] - law_us
    rest_verdict = "PASS" if rest_us <= TARGET_REST_US else "FAIL"
    print(
        f"companion tick (state to setpoint sent) median: {tick_us:.0f} us; datagram to the send "
        f"call {decode_us + result['presend_us_median']:.0f} us = controller {law_us:.0f} us + "
        f"the rest {rest_us:.0f} us (decode {decode_us:.0f} us) "
        f"(target <= {TARGET_REST_US:g} us)  {rest_verdict}"
    )
    wall_us = result["wall_s"] / max(result["ticks"], 1) * 1e6
    print(
        f"per lock-step period: {wall_us:.0f} us wall (<= {PERIOD_US / TARGET_RTF:.0f} us for "
        f"{TARGET_RTF:g}x); companion CPU {result['cpu_us_per_tick']:.0f} us "
        f"({result['system_cpu_us_per_tick']:.0f} us in the kernel), controller "
        f"{result['controller_us_mean']:.0f} us of it (mean); overruns {result['overruns']}; "
        f"rms error {result['rms_position_error_m'] * 1000:.1f} mm"
    )
    return 0 if args.smoke or verdict == "PASS" else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the identification as an independent ground station receives it during a flight.

Three parties, as a user runs them: ``sitl serve`` with two endpoints (the companion's port
and a ground station's, like PX4's 14540 and 14550), ``companion fly`` as a subprocess, and a
pymavlink client here that only listens on the ground station's port. It counts the
companion's NAMED_VALUE_FLOAT ``id_mass`` (forwarded by the SITL) from the first to the last,
per wall second and per vehicle second, and the STATUSTEXT events. Target: >= 2 Hz on both
clocks (the STATUSTEXT events are printed, not judged: whether the estimate converges in a
short flight is the identifier's figure, not the link's).

    python perf/perf_gcs_stream.py [--duration 9.1] [--lockstep] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

from _udp import free_udp_port
from pymavlink import mavutil

TARGET_HZ = 2.0
ONBOARD = mavutil.mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


def rate_hz(times: list[float]) -> float:
    """Messages per second between the first and the last."""
    if len(times) < 2 or times[-1] <= times[0]:
        return 0.0
    return (len(times) - 1) / (times[-1] - times[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=9.1, help="trajectory time, s")
    parser.add_argument("--lockstep", action="store_true", help="lock-step SITL (faster)")
    parser.add_argument("--smoke", action="store_true", help="a short lock-step run")
    args = parser.parse_args()
    duration = 2.5 if args.smoke else args.duration
    lockstep = args.lockstep or args.smoke
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    gcs_port = gcs.port.getsockname()[1]
    port = free_udp_port()
    serve = [sys.executable, "-m", "sitl.cli", "serve", "--seed", "1",
             "--mavlink", f"udpout:127.0.0.1:{port}", "--mavlink", f"udpout:127.0.0.1:{gcs_port}"]  # fmt: skip
    sitl = subprocess.Popen(
        serve + (["--lockstep"] if lockstep else []),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wall: list[float] = []
    vehicle: list[float] = []
    texts: list[str] = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            msg = gcs.recv_match(
                type=["NAMED_VALUE_FLOAT", "STATUSTEXT"], blocking=True, timeout=0.2
            )
            if msg is None or msg.get_srcComponent() != ONBOARD:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.name == "id_mass":
                wall.append(time.monotonic())
                vehicle.append(msg.time_boot_ms / 1000.0)

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    try:
        fly = subprocess.run(
            [sys.executable, "-m", "companion.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
             "--param-error", "0.3", "--duration", f"{duration:g}", "--json"]
            + (["--lockstep"] if lockstep else []),
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        done.set()
        listener.join(2.0)
        sitl.terminate()
        sitl.wait(timeout=10)
        gcs.close()
    if fly.returncode != 0:
        print(fly.stderr, file=sys.stderr)
        return 1
    result = json.loads(fly.stdout)
    wall_hz, vehicle_hz = rate_hz(wall), rate_hz(vehicle)
    ok = min(wall_hz, vehicle_hz) >= TARGET_HZ
    print(
        f"ground station on a second SITL endpoint ({'lock-step' if lockstep else 'real time'}, "
        f"{result['sim_s']:.1f} s flown): {len(wall)} id_mass messages over "
        f"{vehicle[-1] - vehicle[0] if vehicle else 0.0:.1f} vehicle-s"
    )
    print(
        f"identification rate at the ground station: {wall_hz:.1f} Hz wall, {vehicle_hz:.1f} Hz "
        f"vehicle time (target >= {TARGET_HZ:g} Hz); STATUSTEXT: {texts}  "
        f"{'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Tracking with wrong initial parameters: adaptive RMS error within 1.25x of perfect knowledge.

For both controllers, initial mass and inertia errors from -40 % to +80 %; non-adaptive
numbers beside. Motor path, sensor noise on, seeded, 20 s of the eight, in light turbulence
and in still air (where the perfect-parameter error is a few millimetres).

"Perfect parameters" is the same controller, adaptive, started from the true mass and
inertia (error 0): the ratio judged is adaptive(E) / adaptive(0). The non-adaptive law at
error 0 is printed too (it differs from the adaptive one only by the identifier's noise).

Two starts (``sitl fly --start``), each with its own verdict:

- ``takeoff``, the flight ``companion fly`` flies: from the ground, identifying during the
  climb as the paper does, the error measured over the hold and the eights. This is the
  issue's number as a user meets it.
- ``hover``: airborne at the eight's start on the wrong belief from the first instant, a
  harder case: the error of the first second, before the mass is identified, weighs on a
  millimetre-level RMS in still air.

``--udp`` flies the take-off case the way a user does instead: ``companion demo --json``
as a subprocess per flight, i.e. ``companion fly`` against ``sitl serve --lockstep`` over
MAVLink on loopback UDP (the error is then the companion's own, on the measured position).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

from sitl.harness import STARTS, FlightConfig, run_flight

TARGET_RATIO = 1.25
SEED = 3
CONTROLLERS = ("inverse-dynamics", "state-feedback")
UDP_FLIGHT_TIMEOUT_S = 600.0


def _rms(job: tuple[str, str, str, bool, float, float]) -> float:
    start, turbulence, controller, adaptive, error, duration = job
    cfg = FlightConfig(controller=controller, adaptive=adaptive, param_error=error, start=start,
                       duration_s=duration, turbulence=turbulence, seed=SEED)  # fmt: skip
    return run_flight(cfg).summary["rms_position_error_m"]


def _rms_udp(job: tuple[str, str, str, bool, float, float]) -> float:
    _, turbulence, controller, adaptive, error, duration = job
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "companion.cli", "demo", "--json", "--no-plots",
               "--out-dir", out, "--controller", controller, "--param-error", str(error),
               "--duration", str(duration), "--turbulence", turbulence, "--seed", str(SEED),
               "--adaptive" if adaptive else "--no-adaptive"]  # fmt: skip
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=UDP_FLIGHT_TIMEOUT_S, check=False
        )
    try:
        # a non-adaptive flight on a belief far too heavy may not touch down (its height error
        # outlasts the landing) and ends in the landing failsafe: its eight still counts
        return float(json.loads(proc.stdout)["rms_position_error_m"])
    except (ValueError, KeyError, TypeError) as exc:
        raise RuntimeError(
            f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}"
        ) from exc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    parser.add_argument("--start", choices=(*STARTS, "both"), default="both")
    parser.add_argument("--workers", type=int, default=2, help="flights at once")
    parser.add_argument(
        "--udp", action="store_true",
        help="the take-off start through companion demo over MAVLink instead of in-process",
    )  # fmt: skip
    args = parser.parse_args()
    errors = (-0.4, 0.8) if args.smoke else (-0.4, -0.2, 0.2, 0.4, 0.6, 0.8)
    duration = (3.0 if args.udp else 2.0) if args.smoke else 20.0
    conditions = ("light",) if args.smoke else ("light", "none")
    starts = ("takeoff", "hover") if args.start == "both" else (args.start,)
    if args.udp:
        starts = ("takeoff",)
    jobs = [
        (start, turbulence, controller, adaptive, err, duration)
        for start in starts
        for turbulence in conditions
        for controller in CONTROLLERS
        for err in (0.0, *errors)
        for adaptive in (True, False)
    ]
    # a UDP flight is two subprocesses already: threads only wait for them
    pool_type = ThreadPoolExecutor if args.udp else ProcessPoolExecutor
    with pool_type(max(1, args.workers)) as pool:
        rms = dict(zip(jobs, pool.map(_rms_udp if args.udp else _rms, jobs), strict=True))
    verdicts = {}
    for start in starts:
        ok_start = True
        for turbulence in conditions:
            where = ", companion demo over UDP" if args.udp else ""
            print(f"start {start}{where}, turbulence {turbulence}:")
            for controller in CONTROLLERS:

                def get(err, adaptive, start=start, turbulence=turbulence, controller=controller):
                    return rms[(start, turbulence, controller, adaptive, err, duration)]

                perfect = get(0.0, True)
                print(f"  {controller}: perfect parameters RMS {perfect * 1000:.1f} mm adaptive "
                      f"(the reference), {get(0.0, False) * 1000:.1f} mm non-adaptive")  # fmt: skip
                for err in errors:
                    a, n = get(err, True), get(err, False)
                    ok = a <= TARGET_RATIO * perfect
                    ok_start &= ok
                    print(f"    error {err:+.0%}: adaptive {a * 1000:.1f} mm ({a / perfect:.2f}x, "
                          f"target <= {TARGET_RATIO}x) {'PASS' if ok else 'FAIL'}; non-adaptive "
                          f"{n * 1000:.1f} mm ({n / perfect:.2f}x)")  # fmt: skip
        verdicts[start] = ok_start
    for start, ok in verdicts.items():
        what = "as companion fly flies" if start == "takeoff" else "airborne on the wrong belief"
        print(f"tracking within {TARGET_RATIO}x of perfect parameters in every case, start "
              f"{start} ({what}): {'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0 if all(verdicts.values()) or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: real time against lock-step, every vehicle of the family, on the motor path.

Each flight is `sitl serve` (the vehicle's truth) and `companion fly` (its nominal belief 30 %
heavy, `--param-error 0.3`) over loopback UDP, one figure-eight, once in lock-step and once
in real time with the same seed. In real time a cycle flies our answer only if it arrived
before the cycle; otherwise the vehicle flies the command before (the companion tells its
identifier so: `late_answer_periods` in its JSON), and one state in ten goes unanswered (the
flood probe). Judged per vehicle and seed: the real-time flight lands (exit 0), its tracking
RMS is within 1.5x the lock-step flight's plus 2 mm (a busy machine makes more answers late;
the 2 mm is the spread between real-time flights), and its identification is printed beside
the lock-step one (mass, largest principal-moment error, tensor norm, percent).

    python perf/perf_realtime.py [--vehicle NAME ...] [--seeds 2] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import warnings
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from _udp import free_udp_port

from companion.evaluation import identification_errors_pct
from companion.vehicle import FAMILY, family_paths, load_vehicle

PARAM_ERROR = 0.3
RMS_RATIO = 1.5
RMS_SLACK_M = 0.002
"""Real-time tracking RMS may exceed the lock-step flight's by RMS_RATIO x plus this."""
FLIGHT_TIMEOUT_S = 180.0
SMOKE_DURATION_S = 3.0
"""Trajectory seconds of a smoke flight (the hold and part of the eight)."""


def fly(vehicle: str, seed: int, lockstep: bool, duration_s: float | None) -> dict[str, Any]:
    """One `sitl serve` + `companion fly --json` flight; the companion's report."""
    truth, nominal = family_paths(vehicle)
    port = free_udp_port()
    step = ["--lockstep"] if lockstep else []
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", *step, "--seed", str(seed),
         "--truth", str(truth), "--mavlink", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    duration = [] if duration_s is None else ["--duration", f"{duration_s:g}"]
    try:
        done = subprocess.run(
            [sys.executable, "-m", "companion.cli", "fly", *step, "--connect",
             f"udpin:127.0.0.1:{port}", "--nominal", str(nominal), "--param-error",
             str(PARAM_ERROR), "--json", *duration],
            capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S,
        )  # fmt: skip
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    try:
        return json.loads(done.stdout)
    except ValueError:
        return {"exit_code": done.returncode, "error": done.stderr.strip()[-300:]}


def errors_pct(vehicle: str, report: dict[str, Any]) -> dict[str, float] | None:
    """The report's identification errors against the vehicle's truth, percent."""
    ident = report.get("identified")
    if not ident:
        return None
    with warnings.catch_warnings():  # the paper's truth is implausible on purpose
        warnings.simplefilter("ignore")
        truth = load_vehicle(family_paths(vehicle)[0])
    return identification_errors_pct(
        ident["mass_kg"], ident["inertia_kg_m2"], truth.mass_kg, truth.inertia_kg_m2
    )


def _line(label: str, report: dict[str, Any], err: dict[str, float] | None) -> str:
    rms = report.get("rms_position_error_m")
    rms_text = "n/a" if rms is None else f"{rms * 1000:.1f} mm"
    ident = "n/a" if err is None else (
        f"mass {err['mass']:.2f} %, principal {err['principal_max']:.2f} %, "
        f"tensor norm {err['tensor_norm']:.2f} %"
    )  # fmt: skip
    late = report.get("late_answer_periods")
    extra = "" if late is None else f", late answer periods {late}"
    probes = (report.get("link") or {}).get("flood_probe_states")
    extra += "" if not probes else f", probe states {probes}"
    return f"    {label}: exit {report.get('exit_code')}, rms {rms_text}, {ident}{extra}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicle", action="append", choices=FAMILY, help="repeatable")
    parser.add_argument("--seeds", type=int, default=2, help="seeds 1..N per vehicle")
    parser.add_argument(
        "--smoke", action="store_true", help=f"paper, seed 1, {SMOKE_DURATION_S:g} s flights"
    )
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    vehicles = ["paper"] if args.smoke else (args.vehicle or list(FAMILY))
    seeds = range(1, 2 if args.smoke else args.seeds + 1)
    duration = SMOKE_DURATION_S if args.smoke else None
    ok = True
    worst_ratio = 0.0
    for vehicle in vehicles:
        for seed in seeds:
            step = fly(vehicle, seed, True, duration)
            real = fly(vehicle, seed, False, duration)
            rms_step = step.get("rms_position_error_m")
            rms_real = real.get("rms_position_error_m")
            good = real.get("exit_code") == 0 and rms_step is not None and rms_real is not None
            good = good and rms_real <= RMS_RATIO * rms_step + RMS_SLACK_M
            if rms_step and rms_real is not None:
                worst_ratio = max(worst_ratio, rms_real / rms_step)
            ok = ok and good
            print(f"{vehicle} seed {seed}: {'PASS' if good else 'FAIL'}")
            print(_line("lock-step", step, errors_pct(vehicle, step)))
            print(_line("real time", real, errors_pct(vehicle, real)))
    print(
        f"real-time tracking RMS within {RMS_RATIO:g}x lock-step + {RMS_SLACK_M * 1000:g} mm: "
        f"{'PASS' if ok else 'FAIL'} (worst ratio {worst_ratio:.2f}x)"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

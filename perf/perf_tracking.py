"""Tracking with wrong initial parameters: adaptive RMS error within 1.25x of perfect knowledge.

For both controllers and every vehicle of the family (``--vehicle``, default all of
:data:`companion.vehicle.FAMILY`: the paper's and three propeller-realistic quads from 0.68 to
2.75 kg), initial mass and inertia errors from -40 % to +80 %; non-adaptive numbers beside.
Motor path, sensor noise on, seeded (``--seeds``), 20 s of the eight, in light turbulence and
in still air (where the perfect-parameter error is a few millimetres).

"Perfect parameters" is the same controller, adaptive, started from the true mass and
inertia (error 0): the ratio judged is adaptive(E) / adaptive(0). The non-adaptive law at
error 0 is printed too (it differs from the adaptive one only by the identifier's noise).

Two starts (``sitl fly --start``, ``--start``), each with its own verdict:

- ``takeoff`` (default), the flight ``companion fly`` flies: from the ground, identifying
  during the climb as the paper does, the error measured over the hold and the eights. This
  is the issue's number as a user meets it.
- ``hover``: airborne at the eight's start on the wrong belief from the first instant, a
  harder case: the error of the first second, before the mass is identified, weighs on a
  millimetre-level RMS in still air.

A flight whose motors could not deliver an axis of the wrench says so beside its ratio
(``saturation_s``); the table at the end gives the worst ratio per vehicle, seed,
controller and air.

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
import warnings
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any, NamedTuple

from companion.controllers import CONTROLLER_NAMES
from companion.vehicle import (
    FAMILY,
    VehicleFileError,
    VehiclePlausibilityWarning,
    family_paths,
    load_vehicle,
    plausibility_findings,
)
from sitl.harness import STARTS, FlightConfig, run_flight

TARGET_RATIO = 1.25
SEED = 3
CONTROLLERS = CONTROLLER_NAMES
UDP_FLIGHT_TIMEOUT_S = 600.0
SATURATION_NOTE_S = 0.05
"""Axes not delivered for longer than this are printed beside the flight's ratio."""


class Job(NamedTuple):
    """One flight of the benchmark."""

    vehicle: str
    seed: int
    start: str
    turbulence: str
    controller: str
    adaptive: bool
    error: float
    duration_s: float


def _flight(job: Job) -> tuple[float, dict[str, float]]:
    """(RMS position error m, saturation_s) of one in-process flight."""
    truth, nominal = family_paths(job.vehicle)
    cfg = FlightConfig(controller=job.controller, adaptive=job.adaptive, param_error=job.error,
                       start=job.start, duration_s=job.duration_s, turbulence=job.turbulence,
                       seed=job.seed, truth_path=str(truth), nominal_path=str(nominal))  # fmt: skip
    summary = run_flight(cfg).summary
    return summary["rms_position_error_m"], summary["saturation_s"]


def _flight_udp(job: Job) -> tuple[float, dict[str, float]]:
    """:func:`_flight` through ``companion demo`` over MAVLink."""
    truth, nominal = family_paths(job.vehicle)
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "companion.cli", "demo", "--json", "--no-plots",
               "--out-dir", out, "--controller", job.controller,
               "--param-error", str(job.error), "--duration", str(job.duration_s),
               "--turbulence", job.turbulence, "--seed", str(job.seed),
               "--truth", str(truth), "--nominal", str(nominal),
               "--adaptive" if job.adaptive else "--no-adaptive"]  # fmt: skip
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=UDP_FLIGHT_TIMEOUT_S, check=False
        )
    try:
        # a non-adaptive flight on a belief far too heavy may not touch down (its height error
        # outlasts the landing) and ends in the landing failsafe: its eight still counts
        result = json.loads(proc.stdout)
        return float(result["rms_position_error_m"]), dict(result["saturation_s"] or {})
    except (ValueError, KeyError, TypeError) as exc:
        raise RuntimeError(
            f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}"
        ) from exc


def _quiet_plausibility() -> None:
    """Workers do not repeat the plausibility findings :func:`main` prints once."""
    warnings.simplefilter("ignore", VehiclePlausibilityWarning)


def _vehicles(values: list[str] | None) -> tuple[str, ...]:
    """The --vehicle values (repeatable, comma lists) as family names, in FAMILY's order."""
    if not values:
        return FAMILY
    names = {n.strip() for value in values for n in value.split(",") if n.strip()}
    for name in names:
        family_paths(name)  # a clear error for an unknown name
    return tuple(n for n in FAMILY if n in names)


def _saturation_note(saturation_s: dict[str, float]) -> str:
    long = [f"{axis} {s:.1f} s" for axis, s in saturation_s.items() if s > SATURATION_NOTE_S]
    return f"; not delivered: {', '.join(long)}" if long else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    parser.add_argument(
        "--vehicle", action="append", metavar="NAME",
        help=f"family member(s), repeatable or a comma list: {', '.join(FAMILY)} (default all)",
    )  # fmt: skip
    parser.add_argument(
        "--seeds", default=str(SEED), metavar="LIST", help="comma list of seeds (default 3)"
    )
    parser.add_argument("--start", choices=(*STARTS, "both"), default="takeoff")
    parser.add_argument("--workers", type=int, default=2, help="flights at once")
    parser.add_argument(
        "--udp", action="store_true",
        help="the take-off start through companion demo over MAVLink instead of in-process",
    )  # fmt: skip
    args = parser.parse_args()
    try:
        vehicles = _vehicles(args.vehicle)
        seeds = tuple(int(s) for s in args.seeds.split(","))
    except (VehicleFileError, ValueError) as exc:
        print(f"perf_tracking: {exc}", file=sys.stderr)
        return 2
    errors = (0.8,) if args.smoke else (-0.4, -0.2, 0.2, 0.4, 0.6, 0.8)
    duration = (3.0 if args.udp else 2.0) if args.smoke else 20.0
    conditions = ("light",) if args.smoke else ("light", "none")
    starts = ("takeoff", "hover") if args.start == "both" else (args.start,)
    if args.udp:
        starts = ("takeoff",)
    jobs = [
        Job(vehicle, seed, start, turbulence, controller, adaptive, err, duration)
        for vehicle in vehicles
        for seed in seeds
        for start in starts
        for turbulence in conditions
        for controller in CONTROLLERS
        for err in (0.0, *errors)
        for adaptive in (True, False)
    ]
    _quiet_plausibility()
    for vehicle in vehicles:
        for finding in plausibility_findings(load_vehicle(family_paths(vehicle)[0])):
            print(f"vehicle {vehicle} is not a propeller vehicle: {finding}")
    # a UDP flight is two subprocesses already: threads only wait for them
    workers = max(1, args.workers)
    pool = (
        ThreadPoolExecutor(workers)
        if args.udp
        else ProcessPoolExecutor(workers, initializer=_quiet_plausibility)
    )
    with pool:
        flown = dict(zip(jobs, pool.map(_flight_udp if args.udp else _flight, jobs), strict=True))
    worst: dict[tuple[Any, ...], float] = {}
    verdicts: dict[tuple[str, str], bool] = {}
    for vehicle in vehicles:
        for seed in seeds:
            for start in starts:
                ok_start = True
                for turbulence in conditions:
                    where = ", companion demo over UDP" if args.udp else ""
                    print(f"vehicle {vehicle}, seed {seed}, start {start}{where}, "
                          f"turbulence {turbulence}:")  # fmt: skip
                    for controller in CONTROLLERS:
                        ok, ratio = _print_controller(
                            flown, Job(vehicle, seed, start, turbulence, controller, True, 0.0,
                                       duration), errors)  # fmt: skip
                        ok_start &= ok
                        worst[(vehicle, seed, start, controller, turbulence)] = ratio
                verdicts[(vehicle, start)] = verdicts.get((vehicle, start), True) and ok_start
    _print_table(worst, vehicles, seeds, starts, conditions)
    for (vehicle, start), ok in verdicts.items():
        what = "as companion fly flies" if start == "takeoff" else "airborne on the wrong belief"
        print(f"{vehicle}: tracking within {TARGET_RATIO}x of perfect parameters in every case, "
              f"start {start} ({what}): {'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0 if all(verdicts.values()) or args.smoke else 1


def _print_controller(
    flown: dict[Job, tuple[float, dict[str, float]]], perfect_job: Job, errors: tuple[float, ...]
) -> tuple[bool, float]:
    """Print one controller's lines; (every ratio within target, the worst ratio)."""
    perfect, perfect_sat = flown[perfect_job]
    fixed, _ = flown[perfect_job._replace(adaptive=False)]
    print(f"  {perfect_job.controller}: perfect parameters RMS {perfect * 1000:.1f} mm adaptive "
          f"(the reference), {fixed * 1000:.1f} mm non-adaptive"
          f"{_saturation_note(perfect_sat)}")  # fmt: skip
    ok_all, worst = True, 0.0
    for err in errors:
        (a, a_sat), (n, _) = (flown[perfect_job._replace(error=err, adaptive=adaptive)]
                              for adaptive in (True, False))  # fmt: skip
        ratio = a / perfect
        ok = ratio <= TARGET_RATIO
        ok_all &= ok
        worst = max(worst, ratio)
        print(f"    error {err:+.0%}: adaptive {a * 1000:.1f} mm ({ratio:.2f}x, target <= "
              f"{TARGET_RATIO}x) {'PASS' if ok else 'FAIL'}; non-adaptive {n * 1000:.1f} mm "
              f"({n / perfect:.2f}x){_saturation_note(a_sat)}")  # fmt: skip
    return ok_all, worst


def _print_table(
    worst: dict[tuple[Any, ...], float],
    vehicles: tuple[str, ...],
    seeds: tuple[int, ...],
    starts: tuple[str, ...],
    conditions: tuple[str, ...],
) -> None:
    """Worst adaptive / perfect-parameter ratio per vehicle, seed, start and controller."""
    columns = [(c, t) for c in CONTROLLERS for t in conditions]
    print(f"worst adaptive / perfect-parameter RMS ratio, errors -40 % .. +80 % "
          f"(target <= {TARGET_RATIO}x):")  # fmt: skip
    print("  " + f"{'vehicle':<8} {'seed':>4} {'start':<8}"
          + "".join(f" {c[:5]}/{t:<5}" for c, t in columns))  # fmt: skip
    for vehicle in vehicles:
        for seed in seeds:
            for start in starts:
                cells = "".join(
                    f" {worst[(vehicle, seed, start, c, t)]:>10.2f}x" for c, t in columns
                )
                print(f"  {vehicle:<8} {seed:>4} {start:<8}{cells}")


if __name__ == "__main__":
    sys.exit(main())

"""The bench-to-flight chain: calibrate a vehicle's motors on the virtual rig, fly on the file.

For every member of the vehicle family (``companion.vehicle.FAMILY``): the virtual rig
serves the vehicle's truth motors on a real pseudo-terminal, ``bench calibrate`` (the CLI's
own code, run in this process) calibrates the sensors, sweeps every motor and writes a
vehicle file from the vehicle's *nominal* file as its template; the flight then uses that
file as it comes out, as the companion's belief, against the truth:

- in-process, for each seed: :func:`sitl.harness.run_flight` with ``truth_path`` the truth
  and ``nominal_path`` the calibrated file (take-off start, one figure-eight, light
  turbulence, the belief's mass and inertia 30 % heavy as in ``companion demo``);
- beside them, the seed-0 flight on the vehicle's shipped nominal (the truth's motors): what
  the identifier reaches without the bench's errors;
- ``--cli``, once for one vehicle: the whole chain as a user runs it, every step a
  subprocess: ``bench emulate --truth TRUTH``, ``bench calibrate --nominal NOMINAL``,
  ``sitl serve --truth TRUTH --lockstep`` and ``companion fly --nominal <calibrated>``
  over MAVLink on loopback UDP.

Printed per vehicle: the fitted curve error per motor over 1200-1900 us (largest
``|fit/truth - 1|``, and the mean, which is the collective scale error that no identifier
can separate from mass and inertia), the k1 and k2 errors; per seed the identification
errors after the flight (mass, principal, tensor norm, products) and the tracking RMS.
Targets (issue 9): principal <= 1 % and tensor norm <= 3 % for every vehicle and seed.
The rig runs ten times faster than real time with windows a tenth as long (the same
physics as the default 1 s settle and averaging), in lock-step (``bench emulate
--lockstep``, ``bench calibrate --window-clock step``): its clock runs only as the host
steps it, so a rig seed gives the same calibrated file however busy the machine is;
``--rig-clock realtime`` runs it on the wall clock instead, as before.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bench.cli import main as bench_main
from bench.rig import RigOptions, VirtualRig
from companion import arguments
from companion.evaluation import identification_errors_pct
from companion.vehicle import FAMILY, family_paths, load_vehicle
from sitl.harness import FlightConfig, run_flight

TARGET_PRINCIPAL_PCT = 1.0
TARGET_NORM_PCT = 3.0
CURVE_GRID_US = np.arange(1200.0, 1901.0, 10.0)
"""Where the fitted curves are judged (the range a vehicle flies in)."""
TIME_SCALE = 10.0
PARAM_ERROR = 0.3
TURBULENCE = "light"
FLIGHT_S = 9.1
"""The hold, the ramp and one figure-eight."""
RIG_SEED = 1
RIG_CLOCKS = ("step", "realtime")
DWELL_S = 0.0
"""Each motor's creep dwell (board s; 6 is the FSR-402's 60 s creep time constant at x10).
None by default: it halves the propeller vehicles' errors but bends the paper quad's low
curve, which its 5 m yaw ratio makes fail (docs/bench.md)."""
SEEDS = tuple(range(10))
CLI_TIMEOUT_S = 600.0
LINK_TIMEOUT_S = 2.0
STEP_REPLY_TIMEOUT_S = 30.0
SMOKE_CURVE_PCT = 3.0
SMOKE_MASS_PCT = 5.0
"""The smoke run's bounds: a quick bench (100 us steps) and 3 s of flight; loose, but a
broken chain (a wrong template, a biased fit, a flight on thrust the file cannot give)
exceeds them."""


@dataclass(frozen=True)
class BenchSettings:
    """``bench calibrate`` windows (wall seconds, on a rig ``TIME_SCALE`` times faster)."""

    settle_s: float = 0.1
    average_s: float = 0.1
    tare_s: float = 0.1
    cal_window_s: float = 0.1
    pwm_step_us: int = 50
    rig_clock: str = "step"
    dwell_s: float = DWELL_S

    def options(self) -> list[str]:
        """The ``bench calibrate`` options for these settings."""
        slew = f"{1000.0 * TIME_SCALE:g}"
        clock = "step" if self.rig_clock == "step" else "board"
        return ["--window-clock", clock, "--settle", f"{self.settle_s:g}",
                "--average", f"{self.average_s:g}", "--tare", f"{self.tare_s:g}", "--cal-settle", f"{self.cal_window_s:g}",
                "--cal-average", f"{self.cal_window_s:g}", "--pwm-step", str(self.pwm_step_us),
                "--dwell", f"{self.dwell_s:g}",
                "--slew", slew, "--stream-period-ms", "2", "--yes", "--no-plots",
                # wall-clock link checks, loose: the rig shares the machine with the flights
                "--sample-timeout", f"{LINK_TIMEOUT_S:g}", "--stuck-window", f"{LINK_TIMEOUT_S:g}",
                # lock-step: no answer's timing changes a sample, so the bound is only for a
                # rig that died (a loaded machine held a PWM's ACK over 2 s)
                "--reply-timeout", f"{STEP_REPLY_TIMEOUT_S:g}"]  # fmt: skip


QUICK = BenchSettings(
    settle_s=0.03, average_s=0.03, tare_s=0.03, cal_window_s=0.03, pwm_step_us=100, dwell_s=0.0
)


def bench_errors(truth_path: Path, calibrated_path: Path) -> dict:
    """How far the calibrated file's motors are from the truth's: per motor the largest and
    the mean relative curve error over :data:`CURVE_GRID_US`, and the k1 and k2 errors."""
    truth, cal = load_vehicle(truth_path), load_vehicle(calibrated_path)
    curves = {}
    for t, c in zip(truth.motors, cal.motors, strict=True):
        rel = c.curve.thrust_at_pwm_n(CURVE_GRID_US) / t.curve.thrust_at_pwm_n(CURVE_GRID_US) - 1
        curves[t.index] = {"max_pct": 100 * float(np.max(np.abs(rel))),
                           "mean_pct": 100 * float(np.mean(rel))}  # fmt: skip
    return {
        "curves": curves,
        "k1_pct": 100 * (cal.k1_n_m_s2 / truth.k1_n_m_s2 - 1),
        "k2_pct": 100 * (cal.k2_n_s2 / truth.k2_n_s2 - 1),
    }


def calibrate_in_process(name: str, out_dir: Path, rig_seed: int, settings: BenchSettings) -> Path:
    """``bench calibrate`` against a virtual rig of ``name``'s truth; the calibrated file."""
    truth_path, nominal_path = family_paths(name)
    rig_options = RigOptions(
        seed=rig_seed, time_scale=TIME_SCALE, lockstep=settings.rig_clock == "step"
    )
    with VirtualRig(load_vehicle(truth_path), rig_options) as rig:
        argv = ["calibrate", "--port", rig.port, "--nominal", str(nominal_path),
                "--out-dir", str(out_dir), *settings.options()]  # fmt: skip
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = bench_main(argv)
    if code != 0:
        last = err.getvalue().strip().splitlines()[-1:]
        raise RuntimeError(f"bench calibrate for {name} exited with {code}: {' '.join(last)}")
    return out_dir / "vehicle.toml"


def fly_in_process(name: str, calibrated: Path, seed: int, duration_s: float) -> dict:
    """One take-off and figure-eight on the calibrated belief; the harness's summary."""
    truth_path, _ = family_paths(name)
    cfg = FlightConfig(truth_path=str(truth_path), nominal_path=str(calibrated), seed=seed,
                       param_error=PARAM_ERROR, turbulence=TURBULENCE, start="takeoff",
                       duration_s=duration_s)  # fmt: skip
    return run_flight(cfg).summary


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", *args]


def cli_chain(
    name: str,
    work: Path,
    settings: BenchSettings,
    seed: int,
    duration_s: float,
    nominal_path: Path | None = None,
    param_error: float = PARAM_ERROR,
) -> dict:
    """The chain as a user runs it, every step a subprocess (real pty, real UDP).

    ``nominal_path`` is the template ``bench calibrate`` is given (default: ``name``'s
    nominal) and ``param_error`` the ``companion fly --param-error``. Returns ``calibrate``
    (the JSON ``bench calibrate`` printed), ``vehicle`` (the calibrated file), ``flight``
    (the JSON ``companion fly`` printed), ``fly_exit``, ``fly_stderr`` and
    ``identification_error_pct`` (the identified body against the truth file)."""
    from companion.link import Link

    truth_path, family_nominal = family_paths(name)
    nominal_path = nominal_path or family_nominal
    emulate = subprocess.Popen(
        _cli("bench.cli", "emulate", "--truth", str(truth_path), "--json",
             "--time-scale", f"{TIME_SCALE:g}", "--seed", str(RIG_SEED),
             *(["--lockstep"] if settings.rig_clock == "step" else [])),
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        port = json.loads(emulate.stdout.readline())["port"]
        calibrate = subprocess.run(
            _cli("bench.cli", "calibrate", "--port", port, "--nominal", str(nominal_path),
                 "--out-dir", str(work), "--json", *settings.options()),
            capture_output=True, text=True, timeout=CLI_TIMEOUT_S,
        )  # fmt: skip
    finally:
        emulate.terminate()
        emulate.wait(timeout=10)
    if calibrate.returncode != 0:
        raise RuntimeError(
            f"bench calibrate exited with {calibrate.returncode}: {calibrate.stderr}"
        )
    vehicle = work / "vehicle.toml"
    probe = Link("udpin:127.0.0.1:0")
    udp_port = probe.local_port
    probe.close()
    sitl = subprocess.Popen(
        _cli("sitl.cli", "serve", "--lockstep", "--truth", str(truth_path), "--seed", str(seed),
             "--turbulence", TURBULENCE, "--mavlink", f"udpout:127.0.0.1:{udp_port}"),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        fly = subprocess.run(
            _cli("companion.cli", "fly", "--connect", f"udpin:127.0.0.1:{udp_port}", "--lockstep",
                 "--nominal", str(vehicle), "--param-error", f"{param_error:g}",
                 "--duration", f"{duration_s:g}", "--json"),
            capture_output=True, text=True, timeout=CLI_TIMEOUT_S,
        )  # fmt: skip
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    flight = json.loads(fly.stdout) if fly.stdout.strip() else {}
    truth = load_vehicle(truth_path)
    ident = flight.get("identified")
    return {
        "calibrate": json.loads(calibrate.stdout),
        "vehicle": vehicle,
        "flight": flight,
        "fly_exit": fly.returncode,
        "fly_stderr": fly.stderr,
        "identification_error_pct": None
        if ident is None
        else identification_errors_pct(
            ident["mass_kg"], np.array(ident["inertia_kg_m2"]), truth.mass_kg, truth.inertia_kg_m2
        ),
    }


def _bench_lines(name: str, errors: dict) -> list[str]:
    lines = [f"{name}: k1 {errors['k1_pct']:+.2f} %, k2 {errors['k2_pct']:+.2f} %"]
    for m, c in errors["curves"].items():
        lines.append(
            f"  motor {m}: curve error 1200-1900 us max {c['max_pct']:.2f} %, "
            f"mean {c['mean_pct']:+.2f} %"
        )
    return lines


def _flight_line(label: str, error_pct: dict, rms_m: float | None) -> tuple[str, bool]:
    ok = (
        error_pct["principal_max"] <= TARGET_PRINCIPAL_PCT
        and error_pct["tensor_norm"] <= TARGET_NORM_PCT
    )
    rms = "n/a" if rms_m is None else f"{1000 * rms_m:.1f} mm"
    return (
        f"  {label}: mass {error_pct['mass']:.2f} %  principal {error_pct['principal_max']:.2f} %"
        f"  norm {error_pct['tensor_norm']:.2f} %  products {error_pct['product_max']:.1f} %"
        f"  rms {rms}  {'PASS' if ok else 'FAIL'}",
        ok,
    )


def main(argv: list[str] | None = None) -> int:
    """Print the figures with their targets; exit 1 in ``--smoke`` if the chain is broken."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="one vehicle, a quick bench, 3 s")
    parser.add_argument("--vehicles", default=",".join(FAMILY), help="family members to run")
    parser.add_argument("--seeds", type=int, default=len(SEEDS), help="flight seeds 0..N-1")
    parser.add_argument("--rig-seed", type=int, default=RIG_SEED, help="the virtual rig's seed")
    parser.add_argument(
        "--rig-clock",
        choices=RIG_CLOCKS,
        default="step",
        help="the virtual rig's clock: stepped by the host (default) or real time",
    )
    parser.add_argument(
        "--dwell",
        type=arguments.number(at_least=0.0, at_most=600.0),
        default=None,
        metavar="S",
        help=f"creep dwell per motor, board s (default {DWELL_S:g}; 0: none)",
    )
    parser.add_argument("--cli", metavar="VEHICLE", help="also run the whole CLI chain once")
    parser.add_argument("--json", action="store_true", help="one JSON line at the end")
    args = parser.parse_args(argv)
    names = ["paper"] if args.smoke else args.vehicles.split(",")
    seeds = (0,) if args.smoke else tuple(range(args.seeds))
    settings = replace(QUICK if args.smoke else BenchSettings(), rig_clock=args.rig_clock)
    if args.dwell is not None:
        settings = replace(settings, dwell_s=args.dwell)
    duration = 3.0 if args.smoke else FLIGHT_S
    print(
        f"bench-to-flight chain: bench calibrate on the virtual rig (x{TIME_SCALE:g}, step "
        f"{settings.pwm_step_us} us, settle/average {settings.settle_s:g}/{settings.average_s:g} s"
        f" board, dwell {settings.dwell_s:g} s, rig seed {args.rig_seed}, clock {args.rig_clock}),"
        " template = the vehicle's nominal; then in-process flights on the calibrated file"
        f" (take-off + {duration:g} s, {TURBULENCE} turbulence, "
        f"belief {PARAM_ERROR:+.0%} mass/inertia); targets principal <= "
        f"{TARGET_PRINCIPAL_PCT:g} %, norm <= {TARGET_NORM_PCT:g} %"
    )
    started = time.monotonic()
    report: dict = {"vehicles": {}}
    passed = total = 0
    broken: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            truth_path, nominal_path = family_paths(name)
            calibrated = calibrate_in_process(name, Path(tmp) / name, args.rig_seed, settings)
            errors = bench_errors(truth_path, calibrated)
            print("\n".join(_bench_lines(name, errors)), flush=True)
            worst_curve = max(c["max_pct"] for c in errors["curves"].values())
            if worst_curve > SMOKE_CURVE_PCT:
                broken.append(f"{name}: curve error {worst_curve:.2f} %")
            flights = {}
            for seed in seeds:
                summary = fly_in_process(name, calibrated, seed, duration)
                error_pct = summary["identification_error_pct"]
                rms_m = summary["rms_position_error_m"]
                line, ok = _flight_line(f"seed {seed}", error_pct, rms_m)
                print(line, flush=True)
                passed += ok
                total += 1
                if not error_pct["mass"] <= SMOKE_MASS_PCT:
                    broken.append(f"{name} seed {seed}: mass error {error_pct['mass']:.1f} %")
                flights[seed] = {
                    "identification_error_pct": error_pct,
                    "rms_position_error_m": rms_m,
                }
            # The same flight on the shipped nominal (the truth's motors): the identifier's own
            # floor, to tell the bench's share of the errors from the identifier's.
            ref = fly_in_process(name, nominal_path, seeds[0], duration)
            line, _ = _flight_line(
                f"seed {seeds[0]} on the shipped nominal (reference)",
                ref["identification_error_pct"], ref["rms_position_error_m"],
            )  # fmt: skip
            print(line, flush=True)
            report["vehicles"][name] = {
                "bench": errors,
                "flights": flights,
                "reference_pct": ref["identification_error_pct"],
            }
        if args.cli:
            work = Path(tmp) / "cli"
            work.mkdir()
            chain = cli_chain(args.cli, work, settings, seeds[0], duration)
            print(f"{args.cli}, the whole CLI chain over MAVLink (companion fly exit "
                  f"{chain['fly_exit']}):")  # fmt: skip
            cli_errors = bench_errors(family_paths(args.cli)[0], chain["vehicle"])
            print("\n".join(_bench_lines(args.cli, cli_errors)))
            if chain["identification_error_pct"] is not None:
                line, _ = _flight_line(
                    f"seed {seeds[0]}", chain["identification_error_pct"],
                    chain["flight"].get("rms_position_error_m"),
                )  # fmt: skip
                print(line)
            report["cli"] = {
                "bench": cli_errors,
                "fly_exit": chain["fly_exit"],
                "identification_error_pct": chain["identification_error_pct"],
            }
    verdict = "PASS" if passed == total else "FAIL"
    print(
        f"{passed}/{total} flights within principal <= {TARGET_PRINCIPAL_PCT:g} % and norm <= "
        f"{TARGET_NORM_PCT:g} %: {verdict}  [{time.monotonic() - started:.0f} s]"
    )
    if args.json:
        print(json.dumps(report))
    if args.smoke and broken:
        print("smoke: the chain is broken: " + "; ".join(broken), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

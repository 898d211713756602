"""Identification within the first figure-eight, every vehicle of the family: motor path,
sensor noise, seeds 0-9, light and moderate turbulence.

Targets (issue 9 part 5): after one figure-eight (ramp 1 s, hold 0.1 s, period 8 s) flown
from a nominal belief 30 % wrong, in light turbulence the mass and the principal moments
within 0.5 % and the inertia tensor norm (||I_est - I||_F / ||I||_F) within 2 %; in
moderate turbulence the mass within 1.1x the gust-drag floor below (or the 0.5 % target
where the floor is under it) and the inertia to the same targets as in light turbulence.
Judged on the identifier's defaults (the paper's lambda = 0.95 on the inertia block and no
forgetting on the mass, :data:`companion.identification.MASS_FORGETTING`; P0 = 1e5 E, the lag model
on the nominal file's time constant, the actuation parameters of
:mod:`companion.identification`) for every seed: the seed draws the turbulence and the
sensors' noise and turn-on biases, so one lucky seed says little. PASS only if every seed of
every vehicle meets every target.

Vehicles: ``--vehicle NAME`` (repeatable, or a comma list) from the vehicle family (each a
truth file the plant flies and a nominal file the companion believes), default all of them;
``--truth FILE --nominal FILE`` flies one pair of files instead.

Two starts, each judged: ``hover`` (airborne at the eight's start, the identifier sees the
hold and one eight) and ``takeoff`` (from the ground as ``companion fly`` flies: the
identifier also sees the climb, through the lowest, roughest air). ``--start`` picks one.

The floors. The identifier models drag on the ground velocity (the wind is unknown to the
companion), so the drag of the gusts is an unmodelled force. Its mean over the rows the
identifier fits (from its regression's start: not the take-off's rest on the ground and
climb to the hand-over, which it never sees), projected on the mass regressor and weighted
as the mass block's forgetting weights the data (none by default: every row alike;
:func:`gust_drag_floor`, computed from the
truth: an evaluation, not something the companion could know), is the mass error the gusts
alone leave a least-squares estimate on the same data; it is printed beside each seed's mass
error. The inertia has no such floor
from the wind: the drag acts at the centre of mass (the plant's model, eq 8), so the gusts
exert no moment and the rotation rows see the wind only through the motion it causes, which
they model exactly; what limits the inertia is the sensors' noise and the excitation of one
eight.

``--turbulence`` flies one preset; ``--compare`` adds the same seeds without the lag model
(command_lag_s = 0) for comparison (printed, not judged).

``--output attitude`` judges the attitude path (SET_ATTITUDE_TARGET to the SITL's PX4-like
attitude loop), where the identifier is fed with the flight controller's reported motor
outputs (``pwm``: ACTUATOR_OUTPUT_STATUS / SERVO_OUTPUT_RAW, the lag model on; ``rpm``:
ESC_STATUS, measured speeds, the lag model off), ``--motor-output-latency`` s later than the
states (see :mod:`companion.motor_outputs`). By default three streams are flown, each judged:
PWM at 250 Hz (PX4, once per mixer cycle), rpm at 50 Hz and PWM at 50 Hz (ArduPilot's SRx_
streams stop at 50 Hz); ``--motor-outputs pwm|rpm --motor-output-rate HZ`` flies one.
Targets there: mass 0.5 %, principal moments 1 %, tensor norm 3 % with the outputs at 100 Hz
or more; mass 0.5 %, principal 2 %, norm 5 % below. The same seeds are also flown without
motor outputs (the mass-only attitude path as it was) and each stream's tracking ratio to it
printed: judged against 1.05.

Every flight prints one row (vehicle, stream, start, turbulence, seed: each error against its
target, then the row's verdict), each group its count of passing seeds, and at the end a
table of the groups (worst errors, seeds passing, tracking ratio) with the overall verdict.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.identification import (
    IdentifierConfig,
    RegressionFilter,
    mass_forgetting,
    translation_regressor,
)
from companion.model import drag_force_nwu
from companion.motor_outputs import KIND_PWM, KIND_RPM
from companion.vehicle import FAMILY, Vehicle, family_paths, load_vehicle
from sitl.harness import OUTPUTS, STARTS, FlightConfig, run_flight

TARGET_MASS = 0.005
TARGET_PRINCIPAL = 0.005
TARGET_NORM = 0.02
FLOOR_FACTOR = 1.1
"""In moderate turbulence the mass must be within this factor of the gust-drag floor."""
SEEDS = tuple(range(10))
PARAM_ERROR = 0.3
TURBULENCES = ("light", "moderate")
SMOKE_DURATION_S = 2.0
MOTOR_TARGETS = (TARGET_MASS, TARGET_PRINCIPAL, TARGET_NORM)
ATTITUDE_TARGETS = (0.005, 0.01, 0.03)
"""Attitude path, motor outputs at FAST_OUTPUTS_HZ or more: mass, principal max, tensor norm."""
ATTITUDE_TARGETS_SLOW = (0.005, 0.02, 0.05)
FAST_OUTPUTS_HZ = 100.0
TRACKING_RATIO_MAX = 1.05
"""Attitude path: rms tracking with the motor outputs over the mass-only path's, at most."""
ATTITUDE_STREAMS = ((KIND_PWM, 250.0), (KIND_RPM, 50.0), (KIND_PWM, 50.0))
"""The motor-output streams the attitude path is judged on by default: (kind, rate Hz)."""
STREAMS_ALL = "all"


def family() -> dict[str, tuple[str, str]]:
    """The vehicles judged (:data:`companion.vehicle.FAMILY`): name -> (truth, nominal)."""
    out = {}
    for name in FAMILY:
        truth, nominal = family_paths(name)
        out[name] = (str(truth), str(nominal))
    return out


@dataclass(frozen=True)
class Case:
    """One flight of the benchmark."""

    vehicle: str
    truth_path: str
    nominal_path: str
    start: str
    turbulence: str
    seed: int
    duration_s: float
    targets: tuple[float, float, float] = MOTOR_TARGETS
    """mass (light turbulence), principal max, tensor norm."""
    flight: tuple[tuple[str, object], ...] = ()
    """Further :class:`FlightConfig` settings (the output path and its motor outputs)."""
    lag_model: bool = True
    label: str = ""
    reference: bool = False
    """Flown for comparison (the mass-only path, the runs without the lag model): not judged."""


@dataclass(frozen=True)
class Outcome:
    """A flight's errors (relative) and its floor."""

    case: Case
    mass: float
    principal_max: float
    tensor_norm: float
    product_max: float
    floor: float
    com_offset_xy_flu_m: tuple[float, float] | None
    rms_m: float

    @property
    def mass_limit(self) -> float:
        """The mass error this flight is judged against."""
        target = self.case.targets[0]
        if self.case.turbulence == "moderate":
            return max(target, FLOOR_FACTOR * self.floor)
        return target

    @property
    def ok(self) -> bool:
        _, target_p, target_n = self.case.targets
        return (
            self.mass <= self.mass_limit
            and self.principal_max <= target_p
            and self.tensor_norm <= target_n
        )


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def gust_drag_floor(
    series: dict[str, np.ndarray],
    truth: Vehicle,
    forgetting: float,
    period_s: float,
    start_s: float,
    rows_start_s: float | None = None,
    filter_hz: float = IdentifierConfig().filter_hz,
) -> float:
    """Relative mass error the unmodelled gust drag alone leaves the identifier's estimate.

    The identifier's translational rows read M (dv/dt + g e_z) = R T e_z - F_res(v), F_res
    of eq (8) on the ground velocity v; the plant's drag acts on the air-relative velocity
    v - w. The difference d = F_res(v - w) - F_res(v) (NWU, N) is a force the regression
    cannot explain, and the estimate it leaves is M + sum(r . d) / sum(|r|^2), r the mass
    regressor (dv/dt + g e_z). Returns sum(r . d) / (M sum(|r|^2)) on the rows the
    identifier fits, filtered and weighted as it filters and weights them: from
    ``rows_start_s`` (its mass rows' start, the summary's ``mass_rows_start_s``; default
    ``start_s``) on, each period's mean (of its two ends) through the regression filter
    H(s) = wf^2 / (s + wf)^2 (``filter_hz``) from rest at that start, r from the filtered
    velocity's derivative and the filtered constant 1, as the identifier's rows; each row
    weighted by ``forgetting`` (the mass block's lambda,
    :func:`companion.identification.mass_forgetting`; 1 by default, every row alike) per
    RLS iteration that has run since its window closed, the iterations every ``period_s``
    from ``start_s`` (the regression's start, the summary's ``identification_start_s``); the
    open window at the end counts in full. Since the estimate is linear in the rows' force
    side, the identifier replayed with d taken out of its rows misses the truth by its
    error minus this floor (a few thousandths of a percent: docs/companion.md).

    The rows before do not count: on the take-off start they are the rest on the ground and
    the nominal law's climb to the hand-over (about 0.8 s), which no identifier sees, and at
    rest the ground's contact force, not the gust drag, is what the regression would not
    explain. Counting them (as this floor first did, over the whole series) put the
    take-off floors 7-11 % below what the gusts leave on the identifier's own rows; so did,
    by up to 9 %, the rows unfiltered (the filter's start from rest weighs a row by its rise).
    """
    t_all = series["t_s"]
    first = int(np.searchsorted(t_all, (start_s if rows_start_s is None else rows_start_s) - 1e-9))
    # the first row is the period that ends at the first sample at or after the start
    rows = slice(max(first - 1, 0), None)
    t = t_all[rows]
    vel = series["vel_nwu_m_s"][rows]
    k = np.asarray(truth.drag_coefficient_n_s2_m2, dtype=float)
    d = np.array(
        [
            drag_force_nwu(k, euler, v - w) - drag_force_nwu(k, euler, v)
            for euler, v, w in zip(
                series["euler_rad"][rows], vel, series["wind_nwu_m_s"][rows], strict=True
            )
        ]
    )
    # channels: velocity (relative to the first row's start), the constant 1, the drag
    samples = np.concatenate([vel - vel[0], np.ones((len(t), 1)), d], axis=1)
    mid = 0.5 * (samples[1:] + samples[:-1])
    h = RegressionFilter(samples.shape[1], filter_hz)
    h.start_at_rest()
    r = np.empty((len(mid), 3))
    d_rows = np.empty((len(mid), 3))
    for i, (dt, sample) in enumerate(zip(np.diff(t), mid.tolist(), strict=True)):
        y, dy = h.advance_floats(float(dt), sample)
        r[i] = translation_regressor(dy[0], dy[1], dy[2], y[3], truth.gravity_m_s2)
        d_rows[i] = y[4:7]
    t = t[1:]
    # the RLS window each row falls in (1 for the first), as the identifier closes them
    window = np.maximum(np.ceil((t - start_s) / period_s - 1e-9), 1.0)
    weight = forgetting ** (window[-1] - window)
    num = float(np.sum(weight * np.einsum("ni,ni->n", r, d_rows)))
    den = float(np.sum(weight * np.einsum("ni,ni->n", r, r)))
    return num / (truth.mass_kg * den) if den > 0.0 else math.nan


def fly(case: Case) -> Outcome:
    """Fly one case on the identifier's defaults; its errors and floor."""
    ident = IdentifierConfig() if case.lag_model else IdentifierConfig(command_lag_s=0.0)
    cfg = FlightConfig(
        truth_path=case.truth_path, nominal_path=case.nominal_path, turbulence=case.turbulence,
        sensor_noise=True, param_error=PARAM_ERROR, duration_s=case.duration_s,
        identifier=ident, seed=case.seed, start=case.start, record=True, **dict(case.flight),
    )  # fmt: skip
    result = run_flight(cfg)
    e = {k: v / 100 for k, v in result.summary["identification_error_pct"].items()}
    truth = load_vehicle(case.truth_path)
    floor = abs(
        gust_drag_floor(
            result.series, truth, mass_forgetting(ident), ident.update_period_s,
            result.summary["identification_start_s"], result.summary["mass_rows_start_s"],
            ident.filter_hz,
        )
    )  # fmt: skip
    com = result.summary["identified"].get("com_offset_xy_flu_m")
    return Outcome(
        case=case, mass=e["mass"], principal_max=e["principal_max"],
        tensor_norm=e["tensor_norm"], product_max=e["product_max"], floor=floor,
        com_offset_xy_flu_m=None if com is None else (com[0], com[1]),
        rms_m=result.summary["rms_position_error_m"],
    )  # fmt: skip


def _line(o: Outcome) -> str:
    c = o.case
    _, target_p, target_n = c.targets
    mass_rule = (
        f"<= {o.mass_limit:.2%}, 1.1x floor"
        if c.turbulence == "moderate"
        else f"<= {c.targets[0]:.1%}"
    )
    com = (
        ""
        if o.com_offset_xy_flu_m is None
        else f"; CoM offset ({o.com_offset_xy_flu_m[0] * 1e3:+.2f}, "
        f"{o.com_offset_xy_flu_m[1] * 1e3:+.2f}) mm"
    )
    return (
        f"[{c.vehicle}{c.label}, {c.start}, {c.turbulence}, seed {c.seed}, "
        f"{c.duration_s:.1f} s] "
        f"mass {o.mass:.2%} ({mass_rule}) {_verdict(o.mass <= o.mass_limit)} "
        f"(gust-drag floor {o.floor:.2%}); "
        f"principal max {o.principal_max:.2%} (<= {target_p:.1%}) "
        f"{_verdict(o.principal_max <= target_p)} (floor 0); "
        f"tensor norm {o.tensor_norm:.2%} (<= {target_n:.1%}) "
        f"{_verdict(o.tensor_norm <= target_n)}; "
        f"products max {o.product_max:.0%}{com}; rms tracking {o.rms_m * 1000:.1f} mm"
        + ("" if c.reference else f" => {_verdict(o.ok)}")
    )


def _summary(label: str, outcomes: list[Outcome]) -> str:
    passed = sum(o.ok for o in outcomes)
    return (
        f"[{label}] {passed}/{len(outcomes)} seeds pass; worst: mass "
        f"{max(o.mass for o in outcomes):.2%} (floor up to {max(o.floor for o in outcomes):.2%}), "
        f"principal max {max(o.principal_max for o in outcomes):.2%}, "
        f"tensor norm {max(o.tensor_norm for o in outcomes):.2%}"
    )


def _streams(args: argparse.Namespace) -> list[tuple[str, float]]:
    """The attitude path's motor-output streams flown: (kind, rate Hz)."""
    if args.motor_outputs == STREAMS_ALL:
        return list(ATTITUDE_STREAMS)
    rate = 250.0 if args.motor_output_rate is None else args.motor_output_rate
    return [(args.motor_outputs, rate)]


def _variants(args: argparse.Namespace) -> list[Case]:
    """The flights per vehicle, start, turbulence and seed (templates: those fields unset):
    the judged ones first; on the attitude path one per motor-output stream and the
    mass-only path as their tracking reference; with ``--compare`` the first without the
    lag model."""
    blank = Case("", "", "", "", "", 0, 0.0)
    if args.output != "attitude":
        variants = [blank]
    else:
        variants = []
        for kind, rate in _streams(args):
            flight = (("output", "attitude"), ("motor_outputs", kind),
                      ("motor_output_rate_hz", rate),
                      ("motor_output_latency_s", args.motor_output_latency))  # fmt: skip
            targets = ATTITUDE_TARGETS if rate >= FAST_OUTPUTS_HZ else ATTITUDE_TARGETS_SLOW
            label = (f", attitude, {kind} at {rate:g} Hz, "
                     f"{args.motor_output_latency * 1000:g} ms late")  # fmt: skip
            variants.append(replace(blank, targets=targets, flight=flight, label=label))
        variants.append(
            replace(blank, label=", attitude, no motor outputs (mass only)", reference=True,
                    targets=ATTITUDE_TARGETS,
                    flight=(("output", "attitude"), ("motor_outputs", "none")))
        )  # fmt: skip
    if args.compare:
        judged = variants[0]
        variants.append(replace(judged, lag_model=False, reference=True,
                                label=judged.label + ", no lag model"))  # fmt: skip
    return variants


def _vehicle_names(values: list[str] | None, known: dict[str, tuple[str, str]]) -> list[str]:
    if not values:
        return list(known)
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown vehicle {', '.join(unknown)}; the family: {', '.join(known)}")
    return names


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--smoke", action="store_true",
        help="a very short run: seed 0, 2 s, light turbulence, hover start, first vehicle",
    )  # fmt: skip
    parser.add_argument(
        "--vehicle", action="append", metavar="NAME",
        help="a vehicle of the family (repeatable, or a comma list; default: all)",
    )  # fmt: skip
    parser.add_argument("--truth", metavar="FILE", help="fly this truth file (with --nominal)")
    parser.add_argument("--nominal", metavar="FILE", help="the belief for --truth")
    parser.add_argument("--turbulence", choices=(*TURBULENCES, "both"), default="both")
    parser.add_argument("--start", choices=(*STARTS, "both"), default="both")
    parser.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
        help="flights in parallel (default: 2)",
    )  # fmt: skip
    parser.add_argument("--compare", action="store_true", help="also without the lag model")
    parser.add_argument("--output", choices=OUTPUTS, default="motors", help="control path")
    parser.add_argument(
        "--motor-outputs", choices=(KIND_PWM, KIND_RPM, STREAMS_ALL), default=STREAMS_ALL,
        help="attitude path: what the flight controller reports (default all: PWM at 250 Hz, "
        "rpm at 50 Hz, PWM at 50 Hz)",
    )  # fmt: skip
    parser.add_argument("--motor-output-rate", type=float, default=None, metavar="HZ",
                        help="attitude path, with --motor-outputs pwm or rpm: the stream's "
                        "rate (default 250)")  # fmt: skip
    parser.add_argument("--motor-output-latency", type=float, default=0.01, metavar="S",
                        help="attitude path: the outputs' delay behind the states")  # fmt: skip
    args = parser.parse_args()
    if (args.truth is None) != (args.nominal is None):
        parser.error("--truth and --nominal go together")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.motor_output_rate is not None:
        if args.motor_outputs == STREAMS_ALL:
            parser.error("--motor-output-rate goes with --motor-outputs pwm or rpm")
        if not (math.isfinite(args.motor_output_rate) and args.motor_output_rate > 0.0):
            parser.error(f"--motor-output-rate must be > 0, got {args.motor_output_rate}")
    if args.truth is not None:
        for path in (args.truth, args.nominal):
            if not Path(path).is_file():
                parser.error(f"no such vehicle file: {path}")
        known = {Path(args.truth).stem: (args.truth, args.nominal)}
    else:
        known = family()
    names = _vehicle_names(args.vehicle, known)
    base = FlightConfig()
    duration = base.ramp_s + 0.1 + base.period_s  # one figure-eight
    seeds, starts = SEEDS, STARTS if args.start == "both" else (args.start,)
    turbulences = TURBULENCES if args.turbulence == "both" else (args.turbulence,)
    if args.smoke:
        names, seeds, starts, duration = names[:1], (0,), ("hover",), SMOKE_DURATION_S
        turbulences = ("light",)
    variants = _variants(args)
    cases = [
        replace(variant, vehicle=name, truth_path=known[name][0], nominal_path=known[name][1],
                start=start, turbulence=turb, seed=seed, duration_s=duration)
        for variant in variants for name in names for turb in turbulences
        for start in starts for seed in seeds
    ]  # fmt: skip
    outcomes = []
    with ProcessPoolExecutor(args.jobs) as pool:
        # each flight's line as it lands (in the cases' order)
        for o in map(fly, cases) if args.jobs == 1 else pool.map(fly, cases):
            print(_line(o), flush=True)
            outcomes.append(o)
    verdicts = []
    table = []
    judged = [v for v in variants if not v.reference]
    reference = next((v for v in variants if v.label.endswith("(mass only)")), None)
    for name in names:
        for turb in turbulences:
            for start in starts:
                groups = {
                    v.label: [o for o in outcomes if o.case.label == v.label
                              and (o.case.vehicle, o.case.turbulence, o.case.start)
                              == (name, turb, start)]
                    for v in variants
                }  # fmt: skip
                for variant in variants:
                    print(_summary(f"{name}{variant.label}, {start}, {turb}",
                                   groups[variant.label]))  # fmt: skip
                for variant in judged:
                    group = groups[variant.label]
                    verdicts.append(all(o.ok for o in group))
                    ratio = None
                    if reference is not None:
                        # on the attitude path the mass-only path is the tracking reference
                        ratio = float(np.mean([o.rms_m for o in group])
                                      / np.mean([o.rms_m for o in groups[reference.label]]))  # fmt: skip
                        ok = ratio <= TRACKING_RATIO_MAX
                        verdicts.append(ok)
                        print(f"[{name}{variant.label}, {start}, {turb}] rms tracking with the "
                              f"motor outputs / without: {ratio:.3f} (<= {TRACKING_RATIO_MAX}) "
                              f"{_verdict(ok)}")  # fmt: skip
                    table.append((name, variant.label.lstrip(", "), start, turb, group, ratio))
    print()
    print("| vehicle | flight | start | turbulence | mass worst | principal worst "
          "| norm worst | seeds passing | tracking vs mass-only |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, label, start, turb, group, ratio in table:
        track = "-" if ratio is None else f"{ratio:.3f} {_verdict(ratio <= TRACKING_RATIO_MAX)}"
        print(f"| {name} | {label or 'motors'} | {start} | {turb} "
              f"| {max(o.mass for o in group):.2%} | {max(o.principal_max for o in group):.2%} "
              f"| {max(o.tensor_norm for o in group):.2%} "
              f"| {sum(o.ok for o in group)}/{len(group)} | {track} |")  # fmt: skip
    if args.smoke:
        return 0
    ok = all(verdicts)
    print(
        f"identification within the first figure-eight, {len(names)} vehicle(s) x "
        f"{len(seeds)} seeds x {len(starts)} start(s) x {len(turbulences)} turbulence(s): "
        f"{_verdict(ok)}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Identification within the first figure-eight: motor path, moderate turbulence, sensor noise.

Targets: mass and principal moments within 0.5 %, inertia tensor norm within 2 %
(tensor norm: ||I_est - I||_F / ||I||_F), at the end of one figure-eight (ramp 1 s, hold
0.1 s, period 8 s) flown from a nominal belief 30 % wrong. Judged on the identifier's
defaults (the paper's lambda = 0.95 and P0 = 1e5 E; the regression models the motors' lag
with the nominal vehicle file's time constant, a bench-measured belief) over seeds 0..9: the
seed draws the turbulence and the sensors' noise and turn-on biases, so one lucky seed says
little. Every seed is printed; PASS only if every seed meets every target.

Two starts, each judged: ``hover`` (airborne at the eight's start, the identifier sees the
hold and one eight) and ``takeoff`` (from the ground as ``companion fly`` flies: the
identifier also sees the climb, through the lowest, roughest air). ``--start`` picks one.

Beside each seed's mass error the script prints the floor the turbulence sets: the
identifier models drag on the ground velocity (the wind is unknown to the companion), so
the drag of the gusts is an unmodelled force. Its mean over the flight, projected on the
mass regressor and weighted as the identifier's forgetting weights the data
(:func:`gust_drag_floor`, computed from the truth: an evaluation, not something the
companion could know), is the mass error the gusts alone leave a least-squares estimate on
the same data. The identifier's error sits at it; where it is above the target, only
knowing the wind (or flying longer) would bring the mass within it.

``--turbulence`` flies another preset; ``--compare`` adds the same seeds without the lag
model (command_lag_s = 0) for comparison (printed, not judged).

``--output attitude`` judges the attitude path (SET_ATTITUDE_TARGET to the SITL's PX4-like
attitude loop), where the identifier is fed with the flight controller's reported motor
outputs (``--motor-outputs pwm``: ACTUATOR_OUTPUT_STATUS / SERVO_OUTPUT_RAW, the lag model on;
``rpm``: ESC_STATUS, measured speeds, the lag model off) at ``--motor-output-rate`` Hz,
``--motor-output-latency`` s later than the states (see :mod:`companion.motor_outputs`).
Targets there: mass 0.5 %, principal moments 1 %, tensor norm 3 % with the outputs at 100 Hz
or more; principal 2 %, norm 5 % below (ArduPilot's SRx_ streams stop at 50 Hz). The same
seeds are also flown without motor outputs (the mass-only attitude path as it was) and the
tracking ratio printed: judged against 1.05.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from companion.identification import IdentifierConfig
from companion.model import drag_force_nwu
from companion.motor_outputs import KIND_PWM, KIND_RPM
from companion.vehicle import Vehicle, default_nominal_path, default_truth_path, load_vehicle
from sitl.harness import OUTPUTS, STARTS, FlightConfig, run_flight
from sitl.wind import PRESET_W20_KT

TARGET_MASS = 0.005
TARGET_PRINCIPAL = 0.005
TARGET_NORM = 0.02
SEEDS = tuple(range(10))
PARAM_ERROR = 0.3
ATTITUDE_TARGETS = (0.005, 0.01, 0.03)
"""Attitude path, motor outputs at FAST_OUTPUTS_HZ or more: mass, principal max, tensor norm."""
ATTITUDE_TARGETS_SLOW = (0.005, 0.02, 0.05)
FAST_OUTPUTS_HZ = 100.0
TRACKING_RATIO_MAX = 1.05
"""Attitude path: rms tracking with the motor outputs over the mass-only path's, at most."""


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def gust_drag_floor(
    series: dict[str, np.ndarray], truth: Vehicle, forgetting: float, period_s: float
) -> float:
    """Relative mass error the unmodelled gust drag alone gives a least-squares estimate.

    The identifier's translational rows read M (dv/dt + g e_z) = R T e_z - F_res(v), F_res
    of eq (8) on the ground velocity v; the plant's drag acts on the air-relative velocity
    v - w. The difference d = F_res(v - w) - F_res(v) (NWU, N) is a force the regression
    cannot explain, and the estimate it leaves is M + sum(r . d) / sum(|r|^2), r the mass
    regressor (dv/dt + g e_z), with each sample weighted by ``forgetting`` per ``period_s``
    of its age, as the RLS iterations weight it. Returns sum(r . d) / (M sum(|r|^2)).
    """
    t = series["t_s"]
    vel = series["vel_nwu_m_s"]
    k = np.asarray(truth.drag_coefficient_n_s2_m2, dtype=float)
    d = np.array(
        [
            drag_force_nwu(k, euler, v - w) - drag_force_nwu(k, euler, v)
            for euler, v, w in zip(series["euler_rad"], vel, series["wind_nwu_m_s"], strict=True)
        ]
    )
    r = np.gradient(vel, t, axis=0)
    r[:, 2] += truth.gravity_m_s2
    weight = forgetting ** np.floor((t[-1] - t) / period_s)
    num = float(np.sum(weight * np.einsum("ni,ni->n", r, d)))
    den = float(np.sum(weight * np.einsum("ni,ni->n", r, r)))
    return num / (truth.mass_kg * den) if den > 0.0 else math.nan


def run_seeds(
    label: str,
    ident: IdentifierConfig,
    seeds: tuple[int, ...],
    turbulence: str,
    duration_s: float,
    start: str = "hover",
    targets: tuple[float, float, float] = (TARGET_MASS, TARGET_PRINCIPAL, TARGET_NORM),
    rms_out: list[float] | None = None,
    **flight: object,
) -> int:
    """Fly every seed, print its figures; return how many seeds met every target.

    ``flight`` are further :class:`FlightConfig` settings (the output path and its motor
    outputs); each seed's rms tracking error is appended to ``rms_out`` when given."""
    target_m, target_p, target_n = targets
    passed = 0
    above_floor = 0
    worst = {"mass": 0.0, "principal_max": 0.0, "tensor_norm": 0.0}
    truth = load_vehicle(default_truth_path())
    for seed in seeds:
        cfg = FlightConfig(turbulence=turbulence, sensor_noise=True, param_error=PARAM_ERROR,
                           duration_s=duration_s, identifier=ident, seed=seed,
                           start=start, record=True, **flight)  # fmt: skip
        result = run_flight(cfg)
        if rms_out is not None:
            rms_out.append(result.summary["rms_position_error_m"])
        e = {k: v / 100 for k, v in result.summary["identification_error_pct"].items()}
        floor = abs(gust_drag_floor(result.series, truth, ident.forgetting, ident.update_period_s))
        above_floor += floor > target_m
        ok_m = e["mass"] <= target_m
        ok_p = e["principal_max"] <= target_p
        ok_n = e["tensor_norm"] <= target_n
        passed += ok_m and ok_p and ok_n
        for key in worst:
            worst[key] = max(worst[key], e[key])
        print(
            f"[{label}, {start}, {turbulence}, seed {seed}, {duration_s:.1f} s] "
            f"mass {e['mass']:.2%} (<= {target_m:.1%}) {_verdict(ok_m)} "
            f"(gust-drag floor {floor:.2%}); "
            f"principal max {e['principal_max']:.2%} (<= {target_p:.1%}) {_verdict(ok_p)}; "
            f"tensor norm {e['tensor_norm']:.2%} (<= {target_n:.1%}) {_verdict(ok_n)}; "
            f"products max {e['product_max']:.0%}; "
            f"rms tracking {result.summary['rms_position_error_m'] * 1000:.1f} mm"
        )
    print(
        f"[{label}, {start}, {turbulence}] {passed}/{len(seeds)} seeds pass; worst: mass "
        f"{worst['mass']:.2%}, principal max {worst['principal_max']:.2%}, "
        f"tensor norm {worst['tensor_norm']:.2%}; the gust-drag floor alone is above the mass "
        f"target on {above_floor}/{len(seeds)} seeds"
    )
    return passed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run (one seed, 2 s)")
    parser.add_argument("--turbulence", default="moderate", choices=sorted(PRESET_W20_KT))
    parser.add_argument("--compare", action="store_true", help="also without the lag model")
    parser.add_argument("--start", choices=(*STARTS, "both"), default="both")
    parser.add_argument("--output", choices=OUTPUTS, default="motors", help="control path")
    parser.add_argument("--motor-outputs", choices=(KIND_PWM, KIND_RPM), default=KIND_PWM,
                        help="attitude path: what the flight controller reports")  # fmt: skip
    parser.add_argument("--motor-output-rate", type=float, default=250.0, metavar="HZ",
                        help="attitude path: the motor-output stream's rate")  # fmt: skip
    parser.add_argument("--motor-output-latency", type=float, default=0.01, metavar="S",
                        help="attitude path: the outputs' delay behind the states")  # fmt: skip
    args = parser.parse_args()
    flight: dict[str, object] = {"output": args.output}
    targets = (TARGET_MASS, TARGET_PRINCIPAL, TARGET_NORM)
    if args.output == "attitude":
        flight.update(motor_outputs=args.motor_outputs,
                      motor_output_rate_hz=args.motor_output_rate,
                      motor_output_latency_s=args.motor_output_latency)  # fmt: skip
        fast = args.motor_output_rate >= FAST_OUTPUTS_HZ
        targets = ATTITUDE_TARGETS if fast else ATTITUDE_TARGETS_SLOW
    base = FlightConfig()
    duration = 2.0 if args.smoke else base.ramp_s + 0.1 + base.period_s  # one figure-eight
    seeds = (0,) if args.smoke else SEEDS
    tau = load_vehicle(default_nominal_path()).time_constant_s
    starts = STARTS if args.start == "both" else (args.start,)
    verdicts = {}
    label = f"defaults: lag model {tau * 1000:.0f} ms"
    if args.output == "attitude":
        lag = (
            "lag model off" if args.motor_outputs == KIND_RPM else f"lag model {tau * 1000:.0f} ms"
        )
        label = (f"attitude, {args.motor_outputs} at {args.motor_output_rate:g} Hz, "
                 f"{args.motor_output_latency * 1000:g} ms late, {lag}")  # fmt: skip
    for start in starts:
        rms: list[float] = []
        passed = run_seeds(
            label, IdentifierConfig(), seeds, args.turbulence, duration, start, targets,
            rms, **flight,
        )  # fmt: skip
        verdicts[start] = passed == len(seeds)
        if args.output == "attitude":
            before: list[float] = []
            run_seeds("attitude, no motor outputs (mass only)", IdentifierConfig(), seeds,
                      args.turbulence, duration, start, targets, before,
                      output="attitude", motor_outputs="none")  # fmt: skip
            ratio = float(np.mean(rms) / np.mean(before))
            ok = ratio <= TRACKING_RATIO_MAX
            verdicts[start] = verdicts[start] and ok
            print(f"[{start}] rms tracking with the motor outputs / without: {ratio:.3f} "
                  f"(<= {TRACKING_RATIO_MAX}) {_verdict(ok)}")  # fmt: skip
        if args.compare:
            run_seeds("no lag model", IdentifierConfig(command_lag_s=0.0), seeds,
                      args.turbulence, duration, start)  # fmt: skip
    if not args.smoke:
        for start, ok in verdicts.items():
            print(f"identification within the first figure-eight over {len(seeds)} seeds "
                  f"({args.turbulence} turbulence, start {start}): {_verdict(ok)}")  # fmt: skip
    return 0 if all(verdicts.values()) or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

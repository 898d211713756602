"""Bench accuracy: calibrate the virtual rig (default noise) and compare with its truth.

Every motor's fitted thrust must be within 2 % of the rig's truth over the usable range.
Runs the real flow in-process: the rig on a real pseudo-terminal, the pyserial client,
sensor calibration, the sweep (CSV log), the fit. ``--smoke`` does one short run, on the
lock-step rig (``--rig-clock step``): the accuracy it judges needs no real time, and a rig
stepped by the host gives the same samples however loaded the machine is; the full run keeps
the real-time rig by default.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.client import BenchClient, Limits
from bench.outputs import fit_rows
from bench.rig import RigOptions, VirtualRig
from bench.sensor_cal import run_sensor_cal
from bench.sweep import SweepSettings, read_log, run_sweep
from companion.vehicle import default_truth_path, load_vehicle

TARGET_REL = 0.02
TIME_SCALE = 10.0
RIG_CLOCKS = ("realtime", "step")
"""The virtual rig's clock: the wall clock, or stepped by the host (lock-step)."""
STEP_REPLY_TIMEOUT_S = 30.0
"""Lock-step: no reply's timing changes a sample, so the bound on a STEP's ACK is only for a
rig that died (a loaded machine can hold one for over a second)."""


def one_run(
    seed: int, settings: SweepSettings, cal_window_s: float, workdir: Path, rig_clock: str
) -> dict:
    """Calibrate one rig; per motor worst relative error over the usable range."""
    vehicle = load_vehicle(default_truth_path())
    stepped = rig_clock == "step"
    rig_options = RigOptions(seed=seed, time_scale=TIME_SCALE, lockstep=stepped)
    link = {"window_clock": "step", "reply_timeout_s": STEP_REPLY_TIMEOUT_S} if stepped else {}
    with VirtualRig(vehicle, rig_options) as rig:
        with BenchClient.open(
            rig.port, Limits(slew_us_s=8000), log=lambda t: None, **link
        ) as client:
            client.stream(2)
            cal = run_sensor_cal(client, settle_s=cal_window_s, average_s=cal_window_s)
            csv_path = workdir / f"sweep_{seed}.csv"
            run_sweep(client, cal, settings, csv_path)
        truth = rig.truth
    fits, _ = fit_rows(read_log(csv_path), vehicle)
    out = {}
    for m, fit in fits.items():
        lo, hi = fit.usable_range_us
        grid = np.arange(lo, hi + 0.5, 5.0)
        true = truth.static_thrust_n(m, grid)
        err = float(np.max(np.abs(fit.thrust_n(grid) / true - 1)))
        k2_err = abs(fit.k2_n_s2.value / truth.k2_n_s2[m - 1] - 1) if fit.k2_n_s2 else np.nan
        q_err = (
            abs(fit.torque_ratio_m.value / truth.torque_ratio_m[m - 1] - 1)
            if fit.torque_ratio_m
            else np.nan
        )
        out[m] = {"err": err, "range": (lo, hi), "k2_err": k2_err, "q_err": q_err}
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the figures with their targets."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="one short run (a few seconds)")
    parser.add_argument("--seeds", type=int, default=3, help="rigs to calibrate (full mode)")
    parser.add_argument(
        "--rig-clock",
        choices=RIG_CLOCKS,
        default=None,
        help="the virtual rig's clock (default: step with --smoke, realtime otherwise)",
    )
    args = parser.parse_args(argv)
    rig_clock = args.rig_clock or ("step" if args.smoke else "realtime")
    if args.smoke:
        seeds = [1]
        settings = SweepSettings(
            pwm_step_us=100, settle_s=0.03, average_s=0.03, tare_s=0.03, motors=(1,)
        )
        cal_window = 0.02
    else:
        seeds = list(range(1, args.seeds + 1))
        settings = SweepSettings(pwm_step_us=50, settle_s=0.05, average_s=0.1, tare_s=0.1)
        cal_window = 0.1
    print(
        f"bench fit accuracy: virtual rig, default noise, time scale {TIME_SCALE:g}, "
        f"step {settings.pwm_step_us} us, settle {settings.settle_s} s, "
        f"average {settings.average_s} s (board), rig clock {rig_clock}"
    )
    print("seed motor  usable range (us)   max |fit/truth - 1|   target   k2 err   torque err")
    worst = 0.0
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for m, r in one_run(seed, settings, cal_window, Path(tmp), rig_clock).items():
                worst = max(worst, r["err"])
                verdict = "PASS" if r["err"] <= TARGET_REL else "FAIL"
                lo, hi = r["range"]
                print(
                    f"{seed:>4} {m:>5}  {lo:6.0f} .. {hi:6.0f}   {100 * r['err']:10.2f} %"
                    f"          2 %     {100 * r['k2_err']:5.2f} %   {100 * r['q_err']:5.2f} %"
                    f"   {verdict}"
                )
    verdict = "PASS" if worst <= TARGET_REL else "FAIL"
    print(
        f"worst fitted thrust error over the usable range: {100 * worst:.2f} % "
        f"(target <= 2 %) {verdict}  [{time.monotonic() - started:.1f} s]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Sweep throughput: vehicle-seconds of closed-loop flight per wall-clock second.

Targets (issue 5): >= 40 vehicle-s per wall-s on this 2-core machine (1 kHz physics, 250 Hz
control, identification on), and the full default sweep (13 errors x 2 controllers x
adaptive/non-adaptive x 3 seeds, 30 s flights) in under 5 minutes. By default a sample of
the default grid is flown and the full sweep's time is extrapolated from its throughput;
``--full`` flies the whole default grid.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import replace
from pathlib import Path

from sitl.harness import FlightConfig
from sitl.sweep import SweepSpec, run_sweep, sweep_points

THROUGHPUT_TARGET = 40.0
FULL_SWEEP_TARGET_S = 300.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--smoke", action="store_true", help="a few seconds, figures not meaningful"
    )
    parser.add_argument("--full", action="store_true", help="fly the whole default sweep")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()

    full = SweepSpec()
    if args.smoke:
        spec = SweepSpec(
            errors=(0.0, 0.3),
            controllers=("inverse-dynamics",),
            adaptive=(True,),
            seeds=(0,),
            base=replace(FlightConfig(), duration_s=1.0),
        )
    elif args.full:
        spec = full
    else:
        # Every controller and mode at three errors: a fair sample of the full grid's cost.
        spec = SweepSpec(errors=(-0.4, 0.2, 0.8), seeds=(0,))
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_sweep(spec, Path(tmp) / "sweep.jsonl", workers=args.workers)
    rate = outcome.vehicle_s / outcome.wall_s
    full_vehicle_s = len(sweep_points(full)) * full.base.duration_s
    print(f"points flown:              {outcome.flown}")
    print(f"vehicle seconds:           {outcome.vehicle_s:.1f}")
    print(f"wall seconds:              {outcome.wall_s:.2f} ({args.workers} workers)")
    verdict = "PASS" if rate >= THROUGHPUT_TARGET else "FAIL"
    print(
        f"throughput:                {rate:.1f} vehicle-s/s (target >= {THROUGHPUT_TARGET:g}) {verdict}"
    )
    if args.full:
        verdict = "PASS" if outcome.wall_s < FULL_SWEEP_TARGET_S else "FAIL"
        print(
            f"full default sweep:        {outcome.wall_s:.1f} s (target < {FULL_SWEEP_TARGET_S:g} s) {verdict}"
        )
    else:
        est = full_vehicle_s / rate
        verdict = "PASS" if est < FULL_SWEEP_TARGET_S else "FAIL"
        print(
            f"full default sweep (est.): {est:.1f} s for {full_vehicle_s:.0f} vehicle-s "
            f"(target < {FULL_SWEEP_TARGET_S:g} s) {verdict}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Controller update cost: inverse dynamics + one RLS step per call. Target: <= 50 us median."""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from companion.controllers import make_controller
from companion.identification import IdentifierConfig
from companion.state import VehicleState
from companion.trajectory import FigureEight
from companion.vehicle import default_nominal_path, load_vehicle

TARGET_US = 50.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    n = 500 if args.smoke else 20000
    nominal = load_vehicle(default_nominal_path()).with_param_error(0.3)
    traj = FigureEight()
    rng = np.random.default_rng(0)
    results = {}
    for label, cfg in (
        ("RLS step every update", IdentifierConfig(update_period_s=1e-9)),
        ("default (RLS every 0.1 s)", IdentifierConfig()),
    ):
        ctrl = make_controller("inverse-dynamics", nominal, adaptive=True, identifier=cfg)
        times = []
        for k in range(n):
            t = 0.004 * k
            ref = traj.sample(t)
            st = VehicleState(
                t,
                ref.pos_nwu_m + 0.01 * rng.normal(size=3),
                ref.vel_nwu_m_s + 0.05 * rng.normal(size=3),
                0.05 * rng.normal(size=3),
                0.3 * rng.normal(size=3),
            )
            t0 = time.perf_counter()
            ctrl.update(st, ref)
            times.append(time.perf_counter() - t0)
        results[label] = statistics.median(times) * 1e6
        ident = ctrl.identifier
        # random states are not a flight: a frozen identifier (guards tripped) skips its work
        # and makes the median meaningless, so say so
        print(f"  [{label}] identifier healthy: {ident.healthy} {ident.reason}".rstrip())
    worst = max(results.values())
    ok = worst <= TARGET_US
    for label, us in results.items():
        print(f"controller update median ({label}): {us:.1f} us")
    print(f"inverse dynamics + RLS step median: {worst:.1f} us (target <= {TARGET_US:.0f} us) "
          f"{'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0 if ok or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

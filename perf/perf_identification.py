"""Identification within the first figure-eight: motor path, moderate turbulence, sensor noise.

Targets: mass and principal moments within 0.5 %, inertia tensor norm within 2 %
(tensor norm: ||I_est - I||_F / ||I||_F). Printed for the defaults (the regression models
the motors' lag with the nominal vehicle file's time constant, a bench-measured belief) and,
for comparison, without the lag model (command_lag_s = 0). PASS/FAIL is judged on the
defaults over every seed.
"""

from __future__ import annotations

import argparse
import sys

from companion.identification import IdentifierConfig
from companion.vehicle import default_nominal_path, load_vehicle
from sitl.harness import FlightConfig, run_flight

TARGET_MASS = 0.005
TARGET_PRINCIPAL = 0.005
TARGET_NORM = 0.02


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    base = FlightConfig(turbulence="moderate", sensor_noise=True, param_error=0.3)
    duration = 2.0 if args.smoke else base.period_s + base.ramp_s + 0.1  # one figure-eight
    tau = load_vehicle(default_nominal_path()).time_constant_s
    ok_default = True
    for label, ident in (
        (f"defaults: lag model {tau * 1000:.0f} ms", IdentifierConfig()),
        ("no lag model", IdentifierConfig(command_lag_s=0.0)),
    ):
        seeds = (0,) if args.smoke else (0, 1, 2)
        for seed in seeds:
            cfg = FlightConfig(turbulence="moderate", sensor_noise=True, param_error=0.3,
                               duration_s=duration, identifier=ident, seed=seed)  # fmt: skip
            e = run_flight(cfg).summary["identification_error"]
            ok = (e["mass"] <= TARGET_MASS and e["principal_max"] <= TARGET_PRINCIPAL
                  and e["tensor_norm"] <= TARGET_NORM)  # fmt: skip
            if label.startswith("defaults"):
                ok_default &= ok
            print(
                f"[{label}, seed {seed}, {duration:.1f} s] mass {e['mass']:.2%} (<= 0.5 %) "
                f"{'PASS' if e['mass'] <= TARGET_MASS else 'FAIL'}; principal max "
                f"{e['principal_max']:.2%} (<= 0.5 %) "
                f"{'PASS' if e['principal_max'] <= TARGET_PRINCIPAL else 'FAIL'}; tensor norm "
                f"{e['tensor_norm']:.2%} (<= 2 %) {'PASS' if e['tensor_norm'] <= TARGET_NORM else 'FAIL'}; "
                f"products max {e['product_max']:.0%}"
            )
    return 0 if ok_default or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

"""Tracking with wrong initial parameters: adaptive RMS error within 1.25x of perfect knowledge.

For both controllers, initial mass and inertia errors from -40 % to +80 %; non-adaptive
numbers beside. Motor path, sensor noise on, seeded, 20 s, in light turbulence and in
still air (where the perfect-parameter error is a few millimetres, so the start-up transient
from wrong parameters weighs most).

"Perfect parameters" is the same controller, adaptive, started from the true mass and
inertia (error 0): the ratio judged is adaptive(E) / adaptive(0). The non-adaptive law at
error 0 is printed too (it differs from the adaptive one only by the identifier's noise).
"""

from __future__ import annotations

import argparse
import sys

from sitl.harness import FlightConfig, run_flight

TARGET_RATIO = 1.25


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    errors = (-0.4, 0.8) if args.smoke else (-0.4, -0.2, 0.2, 0.4, 0.6, 0.8)
    duration = 2.0 if args.smoke else 20.0
    ok_all = True
    conditions = ("light",) if args.smoke else ("light", "none")
    for turbulence in conditions:
        ok_all &= _condition(turbulence, errors, duration)
    print(f"tracking within {TARGET_RATIO}x of perfect parameters in every case: "
          f"{'PASS' if ok_all else 'FAIL'}")  # fmt: skip
    return 0 if ok_all or args.smoke else 1


def _condition(turbulence: str, errors: tuple[float, ...], duration: float) -> bool:
    ok_all = True
    print(f"turbulence {turbulence}:")
    for controller in ("inverse-dynamics", "state-feedback"):

        def rms(err, adaptive, controller=controller):
            cfg = FlightConfig(controller=controller, adaptive=adaptive, param_error=err,
                               duration_s=duration, turbulence=turbulence, seed=3)  # fmt: skip
            return run_flight(cfg).summary["rms_position_error_m"]

        perfect = rms(0.0, True)
        fixed = rms(0.0, False)
        print(f"{controller}: perfect parameters RMS {perfect * 1000:.1f} mm adaptive "
              f"(the reference), {fixed * 1000:.1f} mm non-adaptive")  # fmt: skip
        for err in errors:
            a, n = rms(err, True), rms(err, False)
            ok = a <= TARGET_RATIO * perfect
            ok_all &= ok
            print(f"  error {err:+.0%}: adaptive {a * 1000:.1f} mm ({a / perfect:.2f}x, target <= "
                  f"{TARGET_RATIO}x) {'PASS' if ok else 'FAIL'}; non-adaptive {n * 1000:.1f} mm "
                  f"({n / perfect:.2f}x)")  # fmt: skip
    return ok_all


if __name__ == "__main__":
    sys.exit(main())

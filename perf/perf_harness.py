"""`sitl fly` speed: 1 kHz physics, 250 Hz control, identification on. Target >= 20x real time."""

from __future__ import annotations

import argparse
import os
import sys
import time

# "On one core": BLAS threads (the state feedback's Riccati solves, the identifier's small
# eigen-decompositions) otherwise spin on the other core and, on a loaded machine, slow the
# flight several-fold. Must be set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from companion.controllers import CONTROLLER_NAMES  # noqa: E402
from sitl.harness import FlightConfig, run_flight  # noqa: E402

TARGET_RATIO = 20.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    duration = 2.0 if args.smoke else 30.0
    ok_all = True
    for controller in CONTROLLER_NAMES:
        cpu0 = time.process_time()
        s = run_flight(FlightConfig(controller=controller, adaptive=True, duration_s=duration,
                                    turbulence="moderate", param_error=0.3)).summary  # fmt: skip
        cpu = time.process_time() - cpu0
        ratio = s["sim_s"] / s["wall_s"]
        ok = ratio >= TARGET_RATIO
        ok_all &= ok
        print(f"{controller} adaptive, {s['sim_s']:.0f} s simulated in {s['wall_s']:.2f} s: "
              f"{ratio:.1f}x real time (target >= {TARGET_RATIO:.0f}x) {'PASS' if ok else 'FAIL'}; "
              f"{s['sim_s'] / cpu:.1f}x on this process's CPU time")  # fmt: skip
    return 0 if ok_all or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

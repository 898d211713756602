"""`sitl fly` speed: 1 kHz physics, 250 Hz control, identification on. Target >= 20x real time."""

from __future__ import annotations

import argparse
import sys

from sitl.harness import FlightConfig, run_flight

TARGET_RATIO = 20.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    duration = 2.0 if args.smoke else 30.0
    ok_all = True
    for controller in ("inverse-dynamics", "state-feedback"):
        s = run_flight(FlightConfig(controller=controller, adaptive=True, duration_s=duration,
                                    turbulence="moderate", param_error=0.3)).summary  # fmt: skip
        ratio = s["sim_s"] / s["wall_s"]
        ok = ratio >= TARGET_RATIO
        ok_all &= ok
        print(f"{controller} adaptive, {s['sim_s']:.0f} s simulated in {s['wall_s']:.2f} s: "
              f"{ratio:.1f}x real time (target >= {TARGET_RATIO:.0f}x) {'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0 if ok_all or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

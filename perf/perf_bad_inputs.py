"""Bad files and arguments through the real console scripts: how many cases, tracebacks,
hangs, non-zero exits and clear one-line errors naming the input (issue 10).

The table is tests/bad_input_cases.py (also walked by tests/test_bad_inputs.py). Usage:
``python perf/perf_bad_inputs.py [--smoke] [--verbose]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from bad_input_cases import CASES, make_files, run_case

SMOKE_CASES = 6
PARALLEL = 4


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help=f"the first {SMOKE_CASES} cases")
    parser.add_argument("--verbose", action="store_true", help="print every case's error line")
    args = parser.parse_args()
    cases = CASES[:SMOKE_CASES] if args.smoke else CASES
    with tempfile.TemporaryDirectory() as tmp:
        make_files(Path(tmp))
        with ThreadPoolExecutor(PARALLEL) as pool:
            outcomes = list(pool.map(lambda c: run_case(c, Path(tmp)), cases))
    hangs = sum(o.exit_code is None for o in outcomes)
    print(f"{'cases':<28}{len(cases):>6}")
    print(f"{'tracebacks':<28}{sum(o.traceback for o in outcomes):>6}")
    print(f"{'hangs':<28}{hangs:>6}")
    print(f"{'non-zero exits':<28}{sum(o.exit_code not in (None, 0) for o in outcomes):>6}")
    print(f"{'clear errors naming input':<28}{sum(o.ok for o in outcomes):>6}")
    for case, out in zip(cases, outcomes, strict=True):
        if args.verbose or not out.ok:
            mark = "ok " if out.ok else "BAD"
            print(f"{mark} {case.name:<40} exit {out.exit_code}: {out.error_line[:100]}")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark cost against a base tree, counted in instructions: noise-free on a shared machine.

Wall-clock figures on this 2-core machine shared by several jobs spread by +-40 % between
runs, so "within 5 % of today's" cannot be judged from them. This script runs the same fixed,
deterministic workloads (perf/_counted.py: the controller update, `sitl fly` for each
controller, a `sitl serve --lockstep` segment, a sweep slice) on this tree and on a base tree
(``--base REF``, exported with ``git archive`` into a temporary directory and imported
through PYTHONPATH, with this venv's dependencies), each under
``valgrind --tool=callgrind`` with only the measured part instrumented, and prints the
instruction-count ratio per workload (target <= 1.05, issue 12) with the wall-time medians
of native runs beside them for reference.

    python perf/perf_compare.py [--base 9ac0f02] [--workloads controller,lockstep] [--repeat 5]

``--smoke`` counts one small workload on this tree against itself (ratio 1.000 expected).
Callgrind runs Python about 50-100x slower: the full comparison takes a few minutes (the two
trees are counted at the same time, a callgrind each: a count does not depend on the load).
``--keep DIR`` keeps the callgrind profiles (``callgrind_annotate DIR/<tree>/cg.out.N``
shows where a workload's instructions go).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from _counted import WORKLOADS

ROOT = Path(__file__).resolve().parent.parent
COUNTED = Path(__file__).resolve().parent / "_counted.py"
TODAY_REF = "9ac0f02"
"""The tree issue 12's "today's figures" refer to (before the module splits)."""
TARGET_RATIO = 1.05
SMOKE_WORKLOADS = ("controller",)
DEFAULT_REPEATS = 5
VALGRIND = "valgrind"
DETERMINISM_ENV = {
    "PYTHONHASHSEED": "0",  # set and dict orders, hence the instruction counts, repeat
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "MAVLINK20": "1",
    "PYTHONWARNINGS": "ignore",
}
_REGION = re.compile(r"^desc: Trigger: Client Request: (\S+)$", re.MULTILINE)
_TOTALS = re.compile(r"^totals: (\d+)$", re.MULTILINE)


class CompareError(Exception):
    """A tree could not be exported or a workload did not run."""


def export_tree(ref: str, into: Path) -> Path:
    """The files of ``ref`` (as committed) in ``into``; a clear error for an unknown ref."""
    proc = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", ref],
                          capture_output=True, check=False)  # fmt: skip
    if proc.returncode != 0:
        raise CompareError(f"git archive {ref}: {proc.stderr.decode().strip()}")
    archive = into / "tree.tar"
    archive.write_bytes(proc.stdout)
    tree = into / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    archive.unlink()
    return tree


def _env(tree: Path) -> dict[str, str]:
    env = {**os.environ, **DETERMINISM_ENV}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(tree), os.environ.get("PYTHONPATH")]))
    return env


def _run(cmd: list[str], tree: Path, what: str) -> str:
    proc = subprocess.run(
        cmd, env=_env(tree), cwd=tree, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise CompareError(f"{what} failed (exit {proc.returncode}):\n{tail}")
    return proc.stdout


def count_instructions(
    tree: Path, workloads: list[str], size: str, out_dir: Path
) -> dict[str, int]:
    """Instructions of each workload's measured part on ``tree``, from one callgrind run."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in out_dir.glob("cg.out*"):
        stale.unlink()
    cmd = [VALGRIND, "-q", "--tool=callgrind", "--instr-atstart=no",
           f"--callgrind-out-file={out_dir / 'cg.out'}",
           sys.executable, str(COUNTED), "--count", "--size", size,
           "--expect-root", str(tree), *workloads]  # fmt: skip
    _run(cmd, tree, f"callgrind on {tree}")
    counts: dict[str, int] = {}
    for part in sorted(out_dir.glob("cg.out.*")):
        text = part.read_text()
        region = _REGION.search(text)
        totals = _TOTALS.search(text)
        if region and totals:
            counts[region.group(1)] = int(totals.group(1))
    missing = [w for w in workloads if w not in counts]
    if missing:
        raise CompareError(f"no callgrind profile for {', '.join(missing)} in {out_dir}")
    return counts


def wall_medians(tree: Path, workloads: list[str], size: str, repeats: int) -> dict[str, float]:
    """Median wall seconds of each workload's measured part, run natively ``repeats`` times."""
    cmd = [sys.executable, str(COUNTED), "--wall", str(repeats), "--size", size,
           "--expect-root", str(tree), *workloads]  # fmt: skip
    out = _run(cmd, tree, f"native runs on {tree}")
    walls = json.loads(out.strip().splitlines()[-1])["wall_s"]
    return {name: statistics.median(walls[name]) for name in workloads}


def _megas(n: int) -> str:
    return f"{n / 1e6:.1f} M"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--base", default=TODAY_REF, help=f"git ref to compare with (default {TODAY_REF})"
    )
    parser.add_argument("--workloads", default=",".join(WORKLOADS), help="comma-separated")
    parser.add_argument(
        "--repeat", type=int, default=DEFAULT_REPEATS, help="native runs for the wall medians"
    )
    parser.add_argument("--keep", type=Path, help="keep the callgrind profiles in this directory")
    parser.add_argument(
        "--smoke", action="store_true", help="one small workload, this tree against itself"
    )
    args = parser.parse_args(argv)
    workloads = list(SMOKE_WORKLOADS) if args.smoke else [w for w in args.workloads.split(",") if w]
    unknown = [w for w in workloads if w not in WORKLOADS]
    if unknown or not workloads:
        parser.error(
            f"--workloads: unknown {unknown[0] if unknown else 'empty'}; one of {', '.join(WORKLOADS)}"
        )
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    if shutil.which(VALGRIND) is None:
        print(
            "perf_compare: valgrind not found (Debian: apt-get install valgrind)", file=sys.stderr
        )
        return 2
    size = "smoke" if args.smoke else "full"
    base_label = "this tree" if args.smoke else args.base
    with tempfile.TemporaryDirectory(prefix="perf_compare_") as tmp:
        profiles = args.keep or Path(tmp) / "profiles"
        try:
            base_tree = ROOT if args.smoke else export_tree(args.base, Path(tmp))
            trees = {"base": base_tree, "this": ROOT}
            # one core each: an instruction count does not depend on what else runs
            with ThreadPoolExecutor(len(trees)) as pool:
                counted = {
                    k: pool.submit(count_instructions, t, workloads, size, profiles / k)
                    for k, t in trees.items()
                }
                counts = {k: future.result() for k, future in counted.items()}
            walls = {k: wall_medians(t, workloads, size, args.repeat) for k, t in trees.items()}
        except CompareError as exc:
            print(f"perf_compare: {exc}", file=sys.stderr)
            return 1
    print(f"instructions (callgrind) and native wall medians ({args.repeat} runs): "
          f"base {base_label} vs this tree {ROOT.name}")  # fmt: skip
    print(f"  {'workload':<22}{'base':>12}{'this':>12}{'ratio':>8}   "
          f"{'wall base':>10}{'wall this':>10}{'ratio':>7}")  # fmt: skip
    worst = 0.0
    for w in workloads:
        ratio = counts["this"][w] / counts["base"][w]
        worst = max(worst, ratio)
        wall_ratio = walls["this"][w] / walls["base"][w]
        print(f"  {w:<22}{_megas(counts['base'][w]):>12}{_megas(counts['this'][w]):>12}{ratio:>8.3f}   "
              f"{walls['base'][w] * 1e3:>8.1f}ms{walls['this'][w] * 1e3:>8.1f}ms{wall_ratio:>7.2f}")  # fmt: skip
    ok = worst <= TARGET_RATIO
    print(
        f"worst instruction ratio: {worst:.3f} (target <= {TARGET_RATIO:.2f}) {'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

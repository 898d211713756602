"""``sitl report``: the paper's figures and a table checking its claims, from a sweep."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from companion.progress import Progress
from sitl.errors import SitlError
from sitl.report import ReportError, build_report
from sitl.sweep import read_results

DESCRIPTION = (
    "Build PNG figures matching the paper's Figs. 5-11 and claims.md, a table that checks "
    "each claim with the measured numbers, from a sweep's results and a few reference flights."
)
DEPRECATED = {"--out": "--out-dir", "--reference-error": "--param-error"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sitl report``."""
    parser.add_argument(
        "--results",
        type=Path,
        default=Path("sweep.jsonl"),
        metavar="FILE",
        help="results of `sitl sweep`",
    )
    parser.add_argument(
        "--out-dir",
        type=Path,
        default=Path("report"),
        metavar="DIR",
        help="folder for the figures and claims.md",
    )
    parser.add_argument(
        "--param-error",
        type=float,
        default=0.3,
        metavar="E",
        help="relative error of the belief in the reference flights",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes for the reference flights (default: one per core)",
    )
    parser.add_argument("--no-plots", action="store_true", help="only the claims table")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (no progress bar)"
    )


def _make_out_dir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot write to --out-dir {path}: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    """Run ``sitl report``."""
    try:
        _make_out_dir(args.out_dir)
        rows = read_results(args.results)
        if not rows:
            raise ReportError(f"{args.results} has no results; run `sitl sweep` first")
        enabled = not (args.quiet or args.json)
        with Progress("sitl report", unit="step", enabled=enabled) as bar:
            report = build_report(
                rows,
                args.out_dir,
                reference_error=args.param_error,
                workers=max(1, args.workers),
                plots=not args.no_plots,
                progress=bar,
            )
    except SitlError as exc:
        print(f"sitl report: {exc}", file=sys.stderr)
        return 2
    if report["figures_skipped"]:
        print(f"sitl report: no figures: {report['figures_skipped']}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, default=str))
    else:
        print(Path(report["table"]).read_text(encoding="utf-8"))
        for f in report["figures"]:
            print(f"wrote {f}")
    return 0

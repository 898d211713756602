"""Subcommand dispatch shared by the console scripts: each subcommand lives in its own module.

A subcommand module exposes ``DESCRIPTION``, ``add_arguments(parser)`` and ``run(args) -> int``.
Only the module of the command being run is imported, so one command's start-up never pays
for another's imports.

The project's own warnings (e.g. ``companion.vehicle.VehiclePlausibilityWarning`` when a
vehicle file's numbers are not a propeller vehicle's) print as one line on stderr,
``PROG: warning: MESSAGE``, once per message (Python's default filter).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence

_OWN_PACKAGES = ("companion", "sitl", "bench")


def _one_line_warnings(prog: str) -> Callable[..., str]:
    """A :func:`warnings.formatwarning` that prints the project's warnings as one line."""
    python_format = warnings.formatwarning

    def format_warning(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        line: str | None = None,
    ) -> str:
        if category.__module__.split(".")[0] in _OWN_PACKAGES:
            return f"{prog}: warning: {message}\n"
        return python_format(message, category, filename, lineno, line)

    return format_warning


def dispatch(
    prog: str, summary: str, commands: Mapping[str, tuple[str, str]], argv: Sequence[str] | None
) -> int:
    """Run ``prog COMMAND ...``; ``commands`` maps a name to (module, one-line help)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help") or args[0] not in commands:
        lines = [f"usage: {prog} COMMAND [options]", "", summary, "", "commands:"]
        lines += [f"  {name:<12} {text}" for name, (_, text) in commands.items()]
        out = sys.stdout if not args or args[0] in ("-h", "--help") else sys.stderr
        if args and args[0] not in ("-h", "--help"):
            print(f"{prog}: unknown command {args[0]!r}", file=sys.stderr)
        print("\n".join(lines), file=out)
        return 0 if out is sys.stdout else 2
    name = args[0]
    warnings.formatwarning = _one_line_warnings(f"{prog} {name}")
    module = importlib.import_module(commands[name][0])
    parser = argparse.ArgumentParser(prog=f"{prog} {name}", description=module.DESCRIPTION)
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args[1:])) or 0)

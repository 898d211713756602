"""Subcommand dispatch shared by the console scripts: each subcommand lives in its own module.

A subcommand module exposes ``DESCRIPTION``, ``add_arguments(parser)`` and ``run(args) -> int``.
Only the module of the command being run is imported, so one command's start-up never pays
for another's imports.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Mapping, Sequence
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (naming the option and the value)
    and exit 2; ``--help`` shows the usage."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` and exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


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
    module = importlib.import_module(commands[name][0])
    parser = OneLineParser(prog=f"{prog} {name}", description=module.DESCRIPTION)
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args[1:])) or 0)

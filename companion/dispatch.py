"""Subcommand dispatch shared by the console scripts: each subcommand lives in its own module.

A subcommand module exposes ``DESCRIPTION``, ``add_arguments(parser)`` and ``run(args) -> int``,
and optionally ``DEPRECATED``, a map from an old option spelling to its new one (the old
spelling still works, hidden from ``--help``, with a warning on stderr: users have scripts).
Only the module of the command being run is imported, so one command's start-up never pays
for another's imports. The shared vocabulary of the options is written down in docs/cli.md.

The project's own warnings (e.g. ``companion.vehicle.VehiclePlausibilityWarning`` when a
vehicle file's numbers are not a propeller vehicle's) print as one line on stderr,
``PROG: warning: MESSAGE``, once per message (Python's default filter).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from typing import NoReturn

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


DISTRIBUTION = "asymquad"
EXIT_ERROR = 1
EXIT_USAGE = 2

# A value such as "-0.4,0.0,0.8": argparse takes anything starting with "-" that is not a
# single number for an option, so "--param-errors -0.4,0.8" would be refused. No option of
# these commands starts with "-" and a digit, so such a token is always a value.
_NEGATIVE_VALUE = re.compile(r"^-\.?\d")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, except where there is none (None, False) or the help
    text already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or "default" in text
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


def version_text(prog: str) -> str:
    """``prog VERSION`` of the installed distribution."""
    try:
        version = metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        version = "unknown (not installed)"
    return f"{prog} {version}"


def rewrite_argv(args: Sequence[str], deprecated: Mapping[str, str], prog: str) -> list[str]:
    """``args`` with deprecated spellings replaced (a warning each on stderr) and negative
    list values joined to their option (``--x -1,2`` -> ``--x=-1,2``)."""
    out: list[str] = []
    for k, token in enumerate(args):
        if token == "--":
            return out + list(args[k:])
        name, eq, value = token.partition("=")
        if name in deprecated:
            new = deprecated[name]
            print(f"{prog}: warning: {name} is deprecated; use {new}", file=sys.stderr)
            token = new + eq + value
        if _NEGATIVE_VALUE.match(token) and out and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={token}"
            continue
        out.append(token)
    return out


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (naming the option and the value)
    and exit 2; ``--help`` shows the usage."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` and exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The parser every subcommand gets: no abbreviations, defaults shown, ``--version``,
    one-line usage errors."""
    parser = OneLineParser(
        prog=prog, description=description, formatter_class=HelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--version", action="version", version=version_text(prog.split()[0]))
    return parser


def dispatch(
    prog: str, summary: str, commands: Mapping[str, tuple[str, str]], argv: Sequence[str] | None
) -> int:
    """Run ``prog COMMAND ...``; ``commands`` maps a name to (module, one-line help)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in ("--version", "-V"):
        print(version_text(prog))
        return 0
    if not args or args[0] in ("-h", "--help") or args[0] not in commands:
        lines = [f"usage: {prog} [--version] COMMAND [options]", "", summary, "", "commands:"]
        lines += [f"  {name:<12} {text}" for name, (_, text) in commands.items()]
        lines += ["", f"`{prog} COMMAND --help` lists a command's options; docs/cli.md the words."]
        out = sys.stdout if not args or args[0] in ("-h", "--help") else sys.stderr
        if args and args[0] not in ("-h", "--help"):
            print(f"{prog}: unknown command {args[0]!r}", file=sys.stderr)
        print("\n".join(lines), file=out)
        return 0 if out is sys.stdout else EXIT_USAGE
    name = args[0]
    warnings.formatwarning = _one_line_warnings(f"{prog} {name}")
    module = importlib.import_module(commands[name][0])
    parser = make_parser(f"{prog} {name}", module.DESCRIPTION)
    module.add_arguments(parser)
    rest = rewrite_argv(args[1:], getattr(module, "DEPRECATED", {}), f"{prog} {name}")
    parsed = parser.parse_args(rest)
    try:
        return int(module.run(parsed) or 0)
    except OSError as exc:
        # a path or device the user named that the command did not check itself: the
        # message names it (strerror and filename), which is all a traceback would add
        print(f"{prog} {name}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR

"""The shared command-line shell: vocabulary, abbreviations off, defaults shown, old spellings."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from bench.cli import COMMANDS as BENCH
from companion.cli import COMMANDS as COMPANION
from companion.dispatch import make_parser, rewrite_argv
from sitl.cli import COMMANDS as SITL

ALL = [
    (prog, name, module)
    for prog, commands in (("companion", COMPANION), ("sitl", SITL), ("bench", BENCH))
    for name, (module, _) in commands.items()
]


def _parser(prog: str, name: str, module_name: str):
    module = importlib.import_module(module_name)
    parser = make_parser(f"{prog} {name}", module.DESCRIPTION)
    module.add_arguments(parser)
    return module, parser


@pytest.mark.parametrize(("prog", "name", "module_name"), ALL)
def test_every_option_has_help_and_abbreviations_are_refused(prog, name, module_name, capsys):
    module, parser = _parser(prog, name, module_name)
    for action in parser._actions:
        if action.option_strings:
            assert action.help, f"{prog} {name} {action.option_strings} has no help"
    text = parser.format_help()
    assert "%%" not in text and "%(" not in text
    for old, new in getattr(module, "DEPRECATED", {}).items():
        assert new in text, f"{new} missing from {prog} {name} --help"
        assert f"{old} " not in text.replace(new, ""), f"old {old} shown in {prog} {name}"
    long_options = [s for a in parser._actions for s in a.option_strings if s.startswith("--")]
    # the longest option cut by one letter must not be taken as the option itself
    option = max(long_options, key=len)
    required = [word for a in parser._actions if a.required for word in (a.option_strings[0], "x")]
    with pytest.raises(SystemExit):
        parser.parse_args([*required, option[:-1], "1"])
    assert f"unrecognized arguments: {option[:-1]}" in capsys.readouterr().err


def test_defaults_are_shown_in_help():
    _, parser = _parser("sitl", "serve", "sitl.serve_cli")
    text = " ".join(parser.format_help().split())
    assert "--physics-rate HZ physics step rate, Hz (default: 1000.0)" in text


def test_deprecated_spelling_is_rewritten_with_a_warning(capsys):
    argv = rewrite_argv(["--vehicle=a.toml", "--rate", "100"], {"--vehicle": "--nominal"}, "x")
    assert argv == ["--nominal=a.toml", "--rate", "100"]
    assert "--vehicle is deprecated; use --nominal" in capsys.readouterr().err


def test_negative_list_after_a_space_is_joined_to_its_option():
    assert rewrite_argv(["--param-errors", "-0.4,0.0,0.8"], {}, "x") == [
        "--param-errors=-0.4,0.0,0.8"
    ]
    assert rewrite_argv(["--x", "1", "--", "-1,2"], {}, "x") == ["--x", "1", "--", "-1,2"]


def test_negative_error_list_reaches_the_sweep_grid():
    from sitl.sweep_cli import add_arguments, spec_from_args

    parser = make_parser("sitl sweep", "")
    add_arguments(parser)
    args = parser.parse_args(rewrite_argv(["--param-errors", "-0.4,0.0,0.8"], {}, "sitl sweep"))
    assert spec_from_args(args).errors == (-0.4, 0.0, 0.8)


@pytest.mark.parametrize("prog", ["companion", "sitl", "bench"])
def test_version_on_each_script_and_command(prog):
    from importlib import metadata

    version = metadata.version("asymquad")
    top = subprocess.run([prog, "--version"], capture_output=True, text=True, check=False)
    assert top.returncode == 0 and top.stdout.strip() == f"{prog} {version}"
    first = next(iter({"companion": COMPANION, "sitl": SITL, "bench": BENCH}[prog]))
    sub = subprocess.run(
        [sys.executable, "-m", f"{prog}.cli", first, "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert sub.returncode == 0 and version in sub.stdout

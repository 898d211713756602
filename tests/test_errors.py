"""companion.errors: one error root for the companion, the only one its CLIs catch; the sitl's
and the bench's CLIs catch their own root and the companion's."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import companion
from companion.errors import CompanionError

CLI_MODULES = ("companion.fly_cli", "companion.demo_cli")
"""The companion's command-line entry points (their ``run`` and the flight they run)."""
CLI_FUNCTIONS = ("run", "fly")


def _companion_modules() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(companion.__path__, "companion."):
        if info.name.endswith("plotting"):  # needs the optional matplotlib
            continue
        names.append(info.name)
    return names


def _companion_exceptions() -> list[type[BaseException]]:
    found = {}
    for name in _companion_modules():
        module = importlib.import_module(name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            is_error = issubclass(obj, Exception) and not issubclass(obj, Warning)
            if is_error and obj.__module__.startswith("companion"):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return list(found.values())


def test_the_companion_defines_its_errors():
    names = {e.__name__ for e in _companion_exceptions()}
    # a few of each layer: the walk over the package found them
    assert {"VehicleFileError", "LinkError", "RuntimeConfigError", "InputError"} <= names


@pytest.mark.parametrize("error", _companion_exceptions(), ids=lambda e: e.__name__)
def test_every_companion_error_derives_from_the_one_root(error):
    assert issubclass(error, CompanionError), f"{error.__module__}.{error.__name__}"


def _caught_names(module_name: str) -> list[tuple[str, str]]:
    """(function, caught name) of every except clause in the CLI entry functions."""
    path = Path(importlib.import_module(module_name).__file__)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in tree.body:
        if not isinstance(node, ast.FunctionDef) or node.name not in CLI_FUNCTIONS:
            continue
        for handler in ast.walk(node):
            if not isinstance(handler, ast.ExceptHandler):
                continue
            assert handler.type is not None, f"{module_name}.{node.name}: a bare except"
            types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
            out += [(node.name, ast.unparse(t)) for t in types]
    return out


@pytest.mark.parametrize("module_name", CLI_MODULES)
def test_cli_entry_points_catch_only_companion_errors(module_name):
    module = importlib.import_module(module_name)
    caught = _caught_names(module_name)
    assert caught, "the entry points handle errors"
    for function, name in caught:
        error = eval(name, vars(module))  # a name the module imports or defines
        assert issubclass(error, CompanionError), f"{module_name}.{function} catches {name}"


def test_a_companion_error_keeps_its_builtin_base():
    from companion.flightlog import FlightLogError
    from companion.link import LinkError, RequestError

    assert issubclass(FlightLogError, OSError)
    assert issubclass(LinkError, RuntimeError)
    assert issubclass(RequestError, ValueError)


OTHER_CLIS = {
    "sitl": ("sitl.fly_cli", "sitl.serve_cli", "sitl.sweep_cli", "sitl.report_cli"),
    "bench": ("bench._options", "bench.emulate_cli"),
}
"""The entry points of the other console scripts (bench's commands run in _options.guarded)."""


def _entry_handlers(module_name: str) -> list[tuple[str, str]]:
    """(function, caught name) of every except clause in ``run``, ``_run_*`` and ``guarded``."""
    path = Path(importlib.import_module(module_name).__file__)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in tree.body:
        entry = isinstance(node, ast.FunctionDef) and (
            node.name in ("run", "guarded") or node.name.startswith("_run_")
        )
        if not entry:
            continue
        for handler in ast.walk(node):
            if isinstance(handler, ast.ExceptHandler):
                assert handler.type is not None, f"{module_name}.{node.name}: a bare except"
                types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
                out += [(node.name, ast.unparse(t)) for t in types]
    return out


@pytest.mark.parametrize(
    ("package", "module_name"), [(pkg, m) for pkg, ms in OTHER_CLIS.items() for m in ms]
)
def test_sitl_and_bench_entry_points_catch_their_root_and_the_companions(package, module_name):
    root = importlib.import_module(f"{package}.errors")
    own = root.SitlError if package == "sitl" else root.BenchError
    module = importlib.import_module(module_name)
    caught = _entry_handlers(module_name)
    assert caught, "the entry points handle errors"
    for function, name in caught:
        error = eval(name, vars(module))  # a name the module imports or defines
        ok = issubclass(error, (own, CompanionError)) or error is KeyboardInterrupt
        assert ok, f"{module_name}.{function} catches {name}"

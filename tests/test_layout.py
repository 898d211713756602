"""The import rules of docs/DESIGN.md section 1, checked on the source (every import, also
those inside functions)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("companion", "sitl", "bench")

PURE_CORES = {
    "companion": (
        "adaptive", "control", "controllers", "evaluation", "frames", "gcs_stream",
        "identification", "inter_sample_fit", "model", "motor_output_model", "motor_outputs",
        "rate_params", "scheduler", "state", "takeoff", "telemetry_gate", "trajectory",
    ),
    "sitl": ("fc", "plant", "sensors", "simulation", "wind"),
    "bench": ("board_info", "fit", "fsr", "limits", "protocol", "rig_model"),
}  # fmt: skip
"""Modules (or packages) of the model floor: numbers in, numbers out."""

SHELL_ONLY = ("socket", "time", "pymavlink", "serial", "select", "selectors", "subprocess",
              "threading", "signal", "asyncio")  # fmt: skip
"""What only a shell may import: I/O, clocks, processes, threads."""


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, tuple[str, ...], int]]:
    """(module, names imported from it, line) for every import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = _module_name(path).rsplit(".", 0 if path.name == "__init__.py" else 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, (), node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, module] if module else base)
            for a in node.names:
                sub = f"{module}.{a.name}"
                if _exists(sub):  # ``from companion import frames``: the module frames
                    out.append((sub, (), node.lineno))
                else:
                    out.append((module, (a.name,), node.lineno))
    return out


def _exists(module: str) -> bool:
    base = ROOT.joinpath(*module.split("."))
    return base.with_suffix(".py").exists() or (base / "__init__.py").exists()


def _top(module: str) -> str:
    return module.split(".")[0]


def _is_pure(module: str) -> bool:
    package, _, rest = module.partition(".")
    return bool(rest) and rest.split(".")[0] in PURE_CORES.get(package, ())


def test_the_pure_cores_named_exist():
    for package, names in PURE_CORES.items():
        for name in names:
            assert _exists(f"{package}.{name}"), name


def test_companion_imports_neither_sitl_nor_bench():
    bad = [
        f"{_module_name(p)}:{line} imports {m}"
        for p in _modules("companion")
        for m, _, line in _imports(p)
        if _top(m) in ("sitl", "bench")
    ]
    assert bad == []


def test_sitl_and_bench_do_not_import_each_other():
    bad = [
        f"{_module_name(p)}:{line} imports {m}"
        for package, other in (("sitl", "bench"), ("bench", "sitl"))
        for p in _modules(package)
        for m, _, line in _imports(p)
        if _top(m) == other
    ]
    assert bad == []


@pytest.mark.parametrize("package", PACKAGES)
def test_pure_cores_import_no_io_clock_or_process(package):
    bad = [
        f"{_module_name(p)}:{line} imports {m}"
        for p in _modules(package)
        if _is_pure(_module_name(p))
        for m, _, line in _imports(p)
        if _top(m) in SHELL_ONLY or (_top(m) in PACKAGES and not _is_pure(m) and not _is_schema(m))
    ]
    assert bad == []


def _is_schema(module: str) -> bool:
    """The vehicle-parameter schema and the error roots: what a pure core may import from
    its package beyond the other pure cores."""
    return module in ("companion.vehicle", "companion.errors", "sitl.errors", "bench.errors")


@pytest.mark.parametrize("package", ("sitl", "bench"))
def test_sitl_and_bench_use_only_companions_public_modules_and_names(package):
    bad = []
    for p in _modules(package):
        for m, names, line in _imports(p):
            if _top(m) != "companion":
                continue
            private = [part for part in m.split(".") if part.startswith("_")]
            private += [n for n in names if n.startswith("_")]
            if private:
                bad.append(f"{_module_name(p)}:{line} imports {m} {private}")
    assert bad == []

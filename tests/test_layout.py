"""The import rules of docs/DESIGN.md section 1, checked on the source (every import, also
those inside functions)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("companion", "sitl", "bench")

PURE_CORES = {
    "companion": (
        "adaptive", "connect_url", "control", "controllers", "esc_status", "evaluation",
        "follow_monitor", "frames", "gcs_stream", "identification", "inter_sample_fit", "model",
        "motor_output_model", "motor_outputs", "plotting", "rate_params", "scheduler", "state",
        "takeoff", "telemetry_gate", "trajectory",
    ),
    "sitl": ("attitude_path", "fc", "plant", "sensors", "simulation", "wind"),
    "bench": ("board_info", "creep", "fit", "fsr", "limits", "protocol", "rig_model", "sweep_rows"),
}  # fmt: skip
"""Modules (or packages) of the model floor: numbers in, numbers out."""

SHARED_WITH_SITL_AND_BENCH = (
    "vehicle", "errors", "wire", "signing", "arguments", "dispatch", "process_env", "progress",
)  # fmt: skip
"""Beyond its pure cores, what of companion sitl and bench may import (docs/DESIGN.md
section 1): the vehicle schema, the error root, the MAVLink framer, link signing, and the
console scripts' shared option types, dispatch, environment and progress bar."""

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


@pytest.mark.parametrize("package", ("sitl", "bench"))
def test_sitl_and_bench_import_of_companion_only_its_cores_and_the_shared_modules(package):
    allowed = (*PURE_CORES["companion"], *SHARED_WITH_SITL_AND_BENCH)
    bad = []
    for p in _modules(package):
        for m, names, line in _imports(p):
            if _top(m) != "companion":
                continue
            # ``from companion import frames`` is the module frames (see _imports)
            parts = m.split(".")
            if len(parts) == 1 or parts[1] not in allowed:
                bad.append(f"{_module_name(p)}:{line} imports {m} {list(names)}")
    assert bad == []


def test_the_shared_modules_named_exist():
    for name in SHARED_WITH_SITL_AND_BENCH:
        assert _exists(f"companion.{name}"), name


TESTED_ELSEWHERE = {
    # the console scripts' plumbing: run as real subprocesses by the CLI tests
    "bench/_options.py": "test_bench_cli.py", "bench/calibrate_cli.py": "test_bench_cli.py",
    "bench/emulate_cli.py": "test_bench_cli.py", "bench/fit_cli.py": "test_bench_cli.py",
    "bench/sensor_cal_cli.py": "test_bench_cli.py", "bench/sweep_cli.py": "test_bench_cli.py",
    "companion/cli.py": "test_dispatch.py", "sitl/cli.py": "test_dispatch.py",
    "sitl/report_cli.py": "test_report.py", "sitl/sweep_cli.py": "test_sweep.py",
    # the firmware-in-the-loop rig's parts: one test module, as they need one built firmware
    "bench/hil/build.py": "test_bench_hil.py", "bench/hil/hands.py": "test_bench_hil.py",
    "bench/hil/raw.py": "test_bench_hil.py", "bench/hil/timing.py": "test_bench_hil.py",
    # parts of a package tested through the package's entry points (the link's transport
    # over real loopback sockets, the runtime's flights against a fake vehicle)
    "companion/identification/identifier.py": "test_identification.py",
    "companion/link/messages.py": "test_link_receive.py",
    "companion/link/motor_reports.py": "test_link.py", "companion/link/preflight.py": "test_link.py",
    "companion/link/stats.py": "test_link_receive.py",
    "companion/link/profiles.py": "test_link.py", "companion/link/resend.py": "test_link_requests.py",
    "companion/link/telemetry.py": "test_link.py", "companion/link/transport.py": "test_link.py",
    "companion/link/vehicle_info.py": "test_link.py",
    "companion/runtime/config.py": "test_runtime.py", "companion/runtime/finite.py": "test_runtime.py",
    "companion/runtime/flight.py": "test_runtime.py",
    "companion/runtime/profiling.py": "test_runtime.py",
    "companion/esc_status.py": "test_link.py",  # packed by the SITL, read by the link
    "companion/state.py": "test_model.py",  # a value type without behaviour of its own
    "sitl/plant/integrator.py": "test_plant.py",  # Plant.step and advance are its loop
    "sitl/server/handlers.py": "test_server.py", "sitl/server/mavlink_server.py": "test_server.py",
    "sitl/server/decode.py": "test_server.py",  # bad, unsigned, unknown frames over UDP
    "sitl/attitude_path.py": "test_harness.py",  # the harness's attitude-path flights
}  # fmt: skip
"""Modules without a tests/test_<module>.py of their own, and the test module that covers
each (docs/DESIGN.md, "Tests")."""


def _mirror_names(path: Path) -> list[str]:
    """The test file names that mirror ``path``: test_<module>.py, with the package and the
    sub-package as prefixes or not (``sitl/fc/modes.py``: test_modes, test_fc_modes, ...)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    package, subs, module = parts[0], parts[1:-1], parts[-1]
    prefixes = ["", f"{package}_"]
    if subs:
        sub = "_".join(subs)
        prefixes += [f"{sub}_", f"{package}_{sub}_"]
    return [f"test_{prefix}{module}.py" for prefix in prefixes]


def _source_modules() -> list[Path]:
    return [p for package in PACKAGES for p in _modules(package) if p.name != "__init__.py"]


def test_every_module_has_its_test_module_or_names_the_one_that_covers_it():
    missing = []
    for path in _source_modules():
        rel = str(path.relative_to(ROOT))
        if rel in TESTED_ELSEWHERE:
            continue
        if not any((ROOT / "tests" / name).exists() for name in _mirror_names(path)):
            missing.append(rel)
    assert missing == []


def test_the_modules_tested_elsewhere_exist_lack_a_mirror_and_name_a_test_that_exists():
    for rel, test in TESTED_ELSEWHERE.items():
        path = ROOT / rel
        assert path.exists(), rel
        assert (ROOT / "tests" / test).exists(), test
        mirrors = [name for name in _mirror_names(path) if (ROOT / "tests" / name).exists()]
        assert mirrors == [], f"{rel} has {mirrors}: drop it from TESTED_ELSEWHERE"


def _imports_the_flight_runtime(path: Path) -> bool:
    return any(
        module == "companion.runtime.flight" or "FlightRuntime" in names
        for module, names, _ in _imports(path)
    )


def test_the_runtimes_pieces_are_its_collaborators_not_its_bases():
    """docs/DESIGN.md section 1: each piece of the runtime takes what it reads and returns its
    step; none imports the flight runtime (not even for a ``self: FlightRuntime``), and
    FlightRuntime has no bases."""
    runtime = ROOT / "companion" / "runtime"
    pieces = [p for p in sorted(runtime.glob("*.py")) if p.name not in ("flight.py", "__init__.py")]
    assert [p.name for p in pieces if _imports_the_flight_runtime(p)] == []
    tree = ast.parse((runtime / "flight.py").read_text(encoding="utf-8"))
    (flight,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "FlightRuntime"]
    assert flight.bases == []

"""Building the firmware ELF and the simulator harness with Debian's packages (a thin shell).

``make`` does the work (bench/firmware/Makefile, bench/hil/Makefile) and keeps what is up to
date, so a build directory shared by a test session or a user's cache builds once.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from bench.errors import BenchError

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
HIL_DIR = Path(__file__).resolve().parent
DEBIAN_PACKAGES = (
    "gcc-avr",
    "avr-libc",
    "binutils-avr",
    "arduino-core-avr",
    "simavr",
    "libsimavr-dev",
    "libsimavrparts1",
    "libelf-dev",
    "pkg-config",
    "make",
    "gcc",
    "libc6-dev",
)
ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")
BUILD_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class Board:
    """A board the sketch builds for, and how the harness wires it."""

    name: str
    mcu: str
    f_cpu_hz: int
    esc_pins: tuple[str, ...]
    """Port letter and bit of each ESC pin (the sketch's ESC_PINS 2, 3, 5, 6)."""
    analog_inputs: int


BOARDS = {
    "mega2560": Board("mega2560", "atmega2560", 16_000_000, ("E4", "E5", "E3", "H3"), 8),
    "uno": Board("uno", "atmega328p", 16_000_000, ("D2", "D3", "D5", "D6"), 8),
}
DEFAULT_BOARD = "mega2560"
"""The board the sketch names (8 analog inputs)."""


class BuildError(BenchError):
    """The firmware or the harness cannot be built (a missing package, a compile error)."""


BUILD_DIR_ENV = "BENCH_HIL_BUILD_DIR"


def default_build_dir() -> Path:
    """``$BENCH_HIL_BUILD_DIR`` if set (a test session shares one), else a per-user cache:
    ``$XDG_CACHE_HOME/asymquad/bench-hil`` (or ``~/.cache/...``)."""
    if os.environ.get(BUILD_DIR_ENV):
        return Path(os.environ[BUILD_DIR_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "asymquad" / "bench-hil"


def missing_tools() -> str | None:
    """What is missing to build and simulate, as one sentence; None when all is there."""
    missing = [t for t in ("make", "avr-gcc", "avr-g++", "cc", "pkg-config") if not shutil.which(t)]
    if shutil.which("pkg-config"):
        probe = subprocess.run(["pkg-config", "--exists", "simavr"], capture_output=True)
        if probe.returncode != 0:
            missing.append("simavr (pkg-config)")
    if not ARDUINO_CORE.is_dir():
        missing.append(str(ARDUINO_CORE))
    if not missing:
        return None
    return (
        f"missing {', '.join(missing)}: apt-get install {' '.join(DEBIAN_PACKAGES)}"
        " (.ci/run installs them)"
    )


def _make(directory: Path, build_dir: Path, *variables: str) -> None:
    reason = missing_tools()
    if reason is not None:
        raise BuildError(reason)
    proc = subprocess.run(
        ["make", "-s", "-C", str(directory), f"BUILD_DIR={build_dir}", *variables],
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-12:]
        raise BuildError(f"make in {directory} failed:\n" + "\n".join(tail))


def build_firmware(board: str = DEFAULT_BOARD, build_dir: Path | None = None) -> Path:
    """The sketch's ELF for ``board`` (built if out of date); warnings fail the build."""
    if board not in BOARDS:
        raise BuildError(f"board {board!r}: choose from {', '.join(BOARDS)}")
    build_dir = Path(build_dir or default_build_dir()).resolve()
    _make(FIRMWARE_DIR, build_dir, f"BOARD={board}")
    return build_dir / f"thrust_rig-{board}.elf"


def build_simulator(build_dir: Path | None = None) -> Path:
    """The simavr harness program (built if out of date)."""
    build_dir = Path(build_dir or default_build_dir()).resolve()
    _make(HIL_DIR, build_dir)
    return build_dir / "simrig"

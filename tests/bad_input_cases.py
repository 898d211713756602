"""A table of bad files and arguments for the real console scripts, and how to run them.

Shared by tests/test_bad_inputs.py (every case must end in one clear error line naming the
input and a non-zero exit, with no traceback and no hang) and perf/perf_bad_inputs.py
(which prints the table's totals). ``{tmp}`` in a case's arguments or expected words is the
directory :func:`make_files` filled.

A case runs either as its own subprocess (:func:`run_case`, the console script exactly as a
user starts it) or, with others, through the scripts' ``main(argv)`` in one fresh interpreter
(:func:`run_cases_in_one_process`, this file run as a script): the interpreter's start-up,
most of a case's second, is paid once.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from companion.vehicle import default_truth_path

TIMEOUT_S = 60.0
"""A case still running after this long hangs (a rejected input takes about a second)."""
START_UP_S = 30.0
"""Ample for an interpreter's start-up and imports on a loaded machine."""
NOT_A_PORT = "udpin:127.0.0.1:0"
"""A connection that opens but where no vehicle ever answers."""


@dataclass(frozen=True)
class Case:
    """One bad input: the console script and its arguments, and what the error must name."""

    name: str
    program: str
    """companion, sitl or bench (run as ``python -m <program>.cli``)."""
    args: tuple[str, ...]
    names: str
    """Text the error line must contain: the option or the file (``{tmp}`` expanded)."""


@dataclass(frozen=True)
class Outcome:
    """How a case ended."""

    exit_code: int | None
    """None when it hung (killed after TIMEOUT_S)."""
    traceback: bool
    error_line: str
    """The last line on stderr that is not a warning."""
    named: bool
    """The error line names the input."""
    stderr: str = ""
    stdout: str = ""

    @property
    def ok(self) -> bool:
        """A clear refusal: one error line naming the input, a non-zero exit, no traceback."""
        return self.exit_code not in (None, 0) and not self.traceback and self.named


def _vehicle_variant(pattern: str, replacement: str) -> str:
    text = default_truth_path().read_text(encoding="utf-8")
    out, count = re.subn(pattern, replacement, text, count=1, flags=re.M)
    if count != 1:
        raise ValueError(f"no {pattern!r} in the truth vehicle file")
    return out


_RESULT_ROW = '{"key": "a", "config": {}, "summary": {}}\n'
_SWEEP_HEADER = ",".join(
    ["host_time_s", "run", "motor", "step", "direction", "phase", "pwm_us", "board_time_ms",
     "armed", *(f"adc_{i + 1}_counts" for i in range(8)), "force_n", "thrust_n", "rpm",
     "voltage_v", "current_a", "torque_n_m"]
)  # fmt: skip
_SWEEP_ROW = "1.0,1,1,0,up,avg,1100,10,1," + ",".join(["100"] * 8) + ",0.5,0.5,,,,"


def make_files(tmp: Path) -> None:
    """Write every bad file the cases use into ``tmp``."""
    files = {
        "latin1.toml": b'schema_version = 1\nname = "caf\xe9"\n',
        "garbage.bin": bytes(range(256)) * 4,
        "deep.toml": ("a = " + "[" * 5000 + "]" * 5000).encode(),
        "nested.toml": ("a = " + "[" * 12 + "]" * 12).encode(),
        "huge.toml": b"#" * (2 << 20),
        "empty.toml": b"",
        "not_toml.toml": b"schema_version = 1\n[body\n",
    }
    variants = {
        "mass_1e300.toml": (r"^mass_kg = .*$", "mass_kg = 1e300"),
        "mass_100.toml": (r"^mass_kg = .*$", "mass_kg = 100.0"),
        "mass_negative.toml": (r"^mass_kg = .*$", "mass_kg = -1.0"),
        "mass_nan.toml": (r"^mass_kg = .*$", "mass_kg = nan"),
        "mass_text.toml": (r"^mass_kg = .*$", 'mass_kg = "heavy"'),
        "inertia_huge.toml": (
            r"^inertia_kg_m2 = .*$",
            "inertia_kg_m2 = [[1e6, 0.0, 0.0], [0.0, 1e6, 0.0], [0.0, 0.0, 1e6]]",
        ),
        "inertia_skew.toml": (
            r"^inertia_kg_m2 = .*$",
            "inertia_kg_m2 = [[0.01, 0.005, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.02]]",
        ),
        "schema_99.toml": (r"^schema_version = .*$", "schema_version = 99"),
        "spin_up.toml": (r'^spin = ".*"$', 'spin = "up"'),
        "curve_falls.toml": (r"^thrust_curve_n = \[", "thrust_curve_n = [9.0, "),
    }
    for name, (pattern, replacement) in variants.items():
        files[name] = _vehicle_variant(pattern, replacement).encode()
    files["results_garbage.jsonl"] = (_RESULT_ROW + "garbage\n" + _RESULT_ROW).encode()
    files["results_bad_byte.jsonl"] = (_RESULT_ROW + '{"key": "\xff"}\n').encode("latin-1")
    files["merged.csv"] = (
        _SWEEP_HEADER + "\r\n" + _SWEEP_ROW[:-8] + _SWEEP_ROW + "\r\n" + _SWEEP_ROW + "\r\n"
    ).encode()
    files["latin1.csv"] = (_SWEEP_HEADER + "\r\n" + _SWEEP_ROW.replace("avg", "\xe4vg")).encode(
        "latin-1"
    )
    files["short.key"] = b"00\n"
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    for name in ("short.key",):
        (tmp / name).chmod(0o600)
    (tmp / "calib").mkdir(exist_ok=True)
    (tmp / "calib" / "sweep.csv").write_text(_SWEEP_HEADER + "\r\n")
    (tmp / "calib" / "sweep.csv.json").write_text('{"schema": "bench-sweep/1", "runs": 1}')
    fifo = tmp / "fifo.toml"
    if not fifo.exists():
        os.mkfifo(fifo)


def _fly(name: str, *args: str, names: str) -> Case:
    return Case(name, "companion", ("fly", "--connect", NOT_A_PORT, "--wait", "1", *args), names)


def _nominal(file: str) -> Case:
    return _fly(f"vehicle file {file}", "--nominal", f"{{tmp}}/{file}", names=f"{{tmp}}/{file}")


VEHICLE_FILES = (
    "latin1.toml", "garbage.bin", "deep.toml", "nested.toml", "huge.toml", "empty.toml",
    "not_toml.toml", "mass_1e300.toml", "mass_100.toml", "mass_negative.toml", "mass_nan.toml",
    "mass_text.toml", "inertia_huge.toml", "inertia_skew.toml", "schema_99.toml",
    "spin_up.toml", "curve_falls.toml", "fifo.toml", "missing.toml",
)  # fmt: skip

CASES: tuple[Case, ...] = (
    *(_nominal(f) for f in VEHICLE_FILES),
    _fly("vehicle file /dev/zero", "--nominal", "/dev/zero", names="/dev/zero"),
    _fly("vehicle file a directory", "--nominal", "{tmp}", names="{tmp}"),
    _fly("--wait nan", "--wait", "nan", names="--wait"),
    _fly("--wait 0", "--wait", "0", names="--wait"),
    _fly(
        "--write-rate-params into a missing folder",
        "--write-rate-params",
        "{tmp}/no/such/rate.params",
        names="--write-rate-params",
    ),
    _fly("--altitude=-5", "--altitude=-5", names="--altitude"),
    _fly("--altitude nan", "--altitude", "nan", names="--altitude"),
    _fly("--param-error 1e308", "--param-error", "1e308", names="--param-error"),
    _fly("--param-error -1", "--param-error=-1", names="--param-error"),
    _fly("--control-rate 0", "--control-rate", "0", names="--control-rate"),
    _fly("--control-rate inf", "--control-rate", "inf", names="--control-rate"),
    _fly("--duration nan", "--duration", "nan", names="--duration"),
    _fly("--size 1e9", "--size", "1e9", names="--size"),
    _fly("--stale-timeout 0", "--stale-timeout", "0", names="--stale-timeout"),
    _fly("--flood-probe 1", "--flood-probe", "1", names="--flood-probe"),
    _fly("--baud abc", "--baud", "abc", names="--baud"),
    Case(
        "--connect port 99999",
        "companion",
        ("fly", "--connect", "udpin:127.0.0.1:99999"),
        "udpin:127.0.0.1:99999",
    ),
    Case(
        "--connect udpout port 0",
        "companion",
        ("fly", "--connect", "udpout:127.0.0.1:0"),
        "udpout:127.0.0.1:0",
    ),
    _fly("--signing-key missing", "--signing-key", "{tmp}/no.key", names="{tmp}/no.key"),
    _fly("--signing-key short", "--signing-key", "{tmp}/short.key", names="{tmp}/short.key"),
    Case("demo --seed -1", "companion", ("demo", "--seed=-1"), "--seed"),
    Case("demo --wind-speed -3", "companion", ("demo", "--wind-speed=-3"), "--wind-speed"),
    Case(
        "demo truth 100 kg",
        "companion",
        ("demo", "--truth", "{tmp}/mass_100.toml"),
        "{tmp}/mass_100.toml",
    ),
    Case("serve --seed -1", "sitl", ("serve", "--seed=-1"), "--seed"),
    Case("serve --speed 0", "sitl", ("serve", "--speed", "0"), "--speed"),
    Case("serve --physics-rate nan", "sitl", ("serve", "--physics-rate", "nan"), "--physics-rate"),
    Case("serve truth nested", "sitl", ("serve", "--truth", "{tmp}/deep.toml"), "{tmp}/deep.toml"),
    Case("serve truth /dev/zero", "sitl", ("serve", "--truth", "/dev/zero"), "/dev/zero"),
    Case(
        "sitl fly --param-error 1e308", "sitl", ("fly", "--param-error", "1e308"), "--param-error"
    ),
    Case("sitl fly --duration nan", "sitl", ("fly", "--duration", "nan"), "--duration"),
    Case(
        "sitl fly truth 100 kg",
        "sitl",
        ("fly", "--truth", "{tmp}/mass_100.toml"),
        "{tmp}/mass_100.toml",
    ),
    Case(
        "sitl fly truth 1e300 kg",
        "sitl",
        ("fly", "--truth", "{tmp}/mass_1e300.toml"),
        "{tmp}/mass_1e300.toml",
    ),
    Case(
        "sweep --param-errors 0:1e9:1e-9",
        "sitl",
        ("sweep", "--param-errors", "0:1e9:1e-9"),
        "--param-errors",
    ),
    Case("sweep --seeds 1e9", "sitl", ("sweep", "--seeds", "1e9"), "--seeds"),
    Case("sweep --workers 0", "sitl", ("sweep", "--workers", "0"), "--workers"),
    Case(
        "sweep --resume garbage line",
        "sitl",
        ("sweep", "--resume", "--results", "{tmp}/results_garbage.jsonl"),
        "{tmp}/results_garbage.jsonl:2",
    ),
    Case(
        "sweep --resume bad byte",
        "sitl",
        ("sweep", "--resume", "--results", "{tmp}/results_bad_byte.jsonl"),
        "{tmp}/results_bad_byte.jsonl:2",
    ),
    Case(
        "bench fit merged row",
        "bench",
        ("fit", "--csv", "{tmp}/merged.csv", "--out-dir", "{tmp}/fit_out"),
        "{tmp}/merged.csv:2",
    ),
    Case(
        "bench fit non-UTF-8 log",
        "bench",
        ("fit", "--csv", "{tmp}/latin1.csv", "--out-dir", "{tmp}/fit_out"),
        "{tmp}/latin1.csv",
    ),
    Case(
        "bench calibrate --resume bad manifest",
        "bench",
        ("calibrate", "--port", "/dev/null", "--resume", "--out-dir", "{tmp}/calib"),
        "{tmp}/calib/sweep.csv.json: settings",
    ),
    Case(
        "bench sweep --pwm-step 0",
        "bench",
        ("sweep", "--port", "/dev/null", "--sensor-cal", "x", "--pwm-step", "0"),
        "--pwm-step",
    ),
    Case(
        "bench sweep --baud -5",
        "bench",
        ("sweep", "--port", "/dev/null", "--sensor-cal", "x", "--baud=-5"),
        "--baud",
    ),
    Case("bench emulate --time-scale 0", "bench", ("emulate", "--time-scale", "0"), "--time-scale"),
)


def _expanded(case: Case, tmp: Path) -> tuple[list[str], str]:
    """The case's arguments and the words its error must name, ``{tmp}`` expanded."""
    args = [a.replace("{tmp}", str(tmp)) for a in case.args]
    return args, case.names.replace("{tmp}", str(tmp))


def _text(output: str | bytes | None) -> str:
    """What a timed-out subprocess had written (bytes or text, whatever Python kept)."""
    return output.decode(errors="replace") if isinstance(output, bytes) else output or ""


def _outcome(exit_code: int | None, stderr: str, names: str, stdout: str) -> Outcome:
    """How a case ended from its exit code (None: hung) and what it wrote."""
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "warning:" not in ln]
    line = lines[-1] if lines else ""
    named = exit_code is not None and names in line
    return Outcome(exit_code, "Traceback" in stderr, line, named, stderr, stdout)


def _python(
    args: Sequence[str], timeout_s: float, cwd: Path | None = None
) -> tuple[int | None, str, str]:
    """Run this interpreter with ``args``, no input: (exit code or None if killed after
    ``timeout_s``, stdout, stderr)."""
    try:
        proc = subprocess.run(
            [sys.executable, *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=dict(os.environ, MAVLINK20="1"),
            stdin=subprocess.DEVNULL,
            cwd=cwd,
        )
    except subprocess.TimeoutExpired as exc:
        return None, _text(exc.stdout), _text(exc.stderr)
    return proc.returncode, proc.stdout, proc.stderr


def run_case(case: Case, tmp: Path, timeout_s: float = TIMEOUT_S) -> Outcome:
    """Run one case as a subprocess of this interpreter; how it ended."""
    args, names = _expanded(case, tmp)
    exit_code, stdout, stderr = _python(["-m", f"{case.program}.cli", *args], timeout_s)
    return _outcome(exit_code, stderr, names, stdout)


def run_cases_in_one_process(
    cases: Sequence[Case], tmp: Path, timeout_s: float = TIMEOUT_S
) -> list[Outcome]:
    """Run ``cases`` one after another through the console scripts' ``main(argv)`` in one
    fresh interpreter working in ``tmp``; how each ended. A case still running after
    ``timeout_s`` hangs; so do the cases never reached when the interpreter as a whole
    outlives two hangs."""
    table = json.dumps([asdict(c) for c in cases])
    _, stdout, stderr = _python([__file__, str(tmp), str(timeout_s), table],
                                2 * timeout_s + START_UP_S, cwd=tmp)  # fmt: skip
    outcomes = [Outcome(**json.loads(line)) for line in stdout.splitlines()]
    # the cases never reached carry what the interpreter said as it ended
    never = Outcome(None, "Traceback" in stderr, "", False, stderr)
    return outcomes + [never] * (len(cases) - len(outcomes))


class _Hung(BaseException):
    """A case outlived its time (a BaseException: the code under test catches Exception)."""


@contextlib.contextmanager
def _fd_captured(fd: int) -> Iterator[list[str]]:
    """Everything written to file descriptor ``fd`` (by Python or not) meanwhile, as the one
    item of the list yielded, once the block ends."""
    text: list[str] = []
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), fd)
        try:
            yield text
        finally:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            text.append(sink.read().decode(errors="replace"))


def _exit_code(exc: SystemExit) -> int:
    """The process's exit code for ``exc`` (a message, as Python does, printed and 1)."""
    if exc.code is None or isinstance(exc.code, int):
        return exc.code or 0
    print(exc.code, file=sys.stderr)
    return 1


def _run_in_this_process(case: Case, tmp: Path, timeout_s: float) -> Outcome:
    """Run one case through its console script's ``main(argv)`` here, as ``python -m
    PROGRAM.cli`` would end: its exit code, an uncaught exception's traceback on stderr, a
    hang when it or a thread it left running outlives ``timeout_s``."""
    args, names = _expanded(case, tmp)
    cli = importlib.import_module(f"{case.program}.cli")
    if args and args[0] in cli.COMMANDS:
        # the command's module imported before the clock starts: a loaded machine's imports
        # are not the command hanging
        importlib.import_module(cli.COMMANDS[args[0]][0])
    before = set(threading.enumerate())

    def hung(signum: int, frame: object) -> None:
        raise _Hung

    exit_code: int | None
    with _fd_captured(2) as stderr, _fd_captured(1) as stdout:
        signal.signal(signal.SIGALRM, hung)
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        try:
            exit_code = int(cli.main(args) or 0)
        except SystemExit as exc:
            exit_code = _exit_code(exc)
        except _Hung:
            exit_code = None
        except Exception:  # the interpreter would print it and exit 1
            traceback.print_exc()
            exit_code = 1
        finally:
            left_s, _ = signal.setitimer(signal.ITIMER_REAL, 0)
        # the interpreter waits for the threads the command left running before it exits
        for thread in set(threading.enumerate()) - before:
            if not thread.daemon:
                thread.join(left_s)
                if thread.is_alive():
                    exit_code = None
    return _outcome(exit_code, stderr[0], names, stdout[0])


def _main(argv: Sequence[str]) -> int:
    """``bad_input_cases.py TMP TIMEOUT_S CASES_JSON``: run the cases here, one JSON
    :class:`Outcome` a line on stdout as each ends."""
    tmp, timeout_s, table = argv
    for fields in json.loads(table):
        case = Case(**{**fields, "args": tuple(fields["args"])})
        outcome = _run_in_this_process(case, Path(tmp), float(timeout_s))
        print(json.dumps(asdict(outcome)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))

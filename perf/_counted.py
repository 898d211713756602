"""The fixed workloads that perf_compare.py measures, run in one process per tree.

``python perf/_counted.py --count controller fly-inverse-dynamics ...`` under
``valgrind --tool=callgrind --instr-atstart=no`` instruments only each workload's measured
part (imports, recording and set-up run uninstrumented, at near-native speed) and dumps one
profile per workload, labelled with its name. ``--wall REPEATS`` runs the same parts natively
and prints their wall times as one JSON line. The tree under test is whatever ``companion``
and ``sitl`` resolve to (perf_compare.py puts it first on PYTHONPATH): only public names that
every compared tree has are used here.

The workloads are deterministic (seeded flights, a fixed number of periods), so an
instruction count repeats to a fraction of a per mille, where the wall time of the same work
spreads by tens of per cent on a shared machine.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import mmap
import os
import platform
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import replace
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MAVLINK20", "1")

CONTROL_RATE_HZ = 250.0
CONTROLLER_UPDATES = {"full": 1000, "smoke": 50}
"""Adaptive inverse-dynamics updates replayed on recorded states (perf_controller's work)."""
FLY_DURATION_S = 2.0
"""Each controller's in-process flight (perf_harness's work, `sitl fly`)."""
LOCKSTEP_PERIODS = 500
"""Lock-step periods `sitl serve --lockstep` serves (perf_sitl_lockstep's work)."""
SWEEP_ERRORS = (0.0, 0.3)
SWEEP_DURATION_S = 1.0
"""A slice of the sweep grid, flown in-process (perf_sweep's work)."""
CLIENT_REPLY_TIMEOUT_S = 120.0
"""The lock-step client's patience: the server under callgrind answers 50-100x slower."""

# Valgrind's client-request ABI on x86-64 (valgrind.h, VALGRIND_DO_CLIENT_REQUEST_EXPR):
# %rax points at six words (the request and its arguments), %rdx holds the default result;
# the rotations of %rdi by 3, 13, 61 and 51 bits (a no-op on a real CPU) followed by
# `xchg %rbx,%rbx` are the marker valgrind's translator recognises. Outside valgrind the
# sequence returns the default. Built from bytes so that no compiler or header is needed.
_CLIENT_REQUEST_X86_64 = bytes.fromhex(
    "4889f8"  # mov %rdi,%rax      (the argument block)
    "31d2"  # xor %edx,%edx        (default result 0)
    "48c1c703" "48c1c70d" "48c1c73d" "48c1c733"  # rol $3/$13/$61/$51,%rdi
    "4887db"  # xchg %rbx,%rbx     (the request)
    "4889d0"  # mov %rdx,%rax
    "c3"  # ret
)  # fmt: skip
_CALLGRIND_BASE = (ord("C") << 24) | (ord("T") << 16)  # VG_USERREQ_TOOL_BASE('C','T')
CALLGRIND_DUMP_STATS_AT = _CALLGRIND_BASE + 3
CALLGRIND_START_INSTRUMENTATION = _CALLGRIND_BASE + 4
CALLGRIND_STOP_INSTRUMENTATION = _CALLGRIND_BASE + 5
CALLGRIND_ZERO_STATS = _CALLGRIND_BASE + 1

Measure = Callable[[], AbstractContextManager[None]]
"""Wraps the measured part of a workload (counted or timed)."""


class Callgrind:
    """Callgrind's client requests, issued from Python through a few bytes of machine code."""

    def __init__(self) -> None:
        if platform.machine() not in ("x86_64", "AMD64"):
            raise SystemExit(
                f"_counted.py: valgrind client requests need x86-64, not {platform.machine()}"
            )
        self._page = mmap.mmap(
            -1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC
        )
        self._page.write(_CLIENT_REQUEST_X86_64)
        address = ctypes.addressof(ctypes.c_char.from_buffer(self._page))
        self._call = ctypes.CFUNCTYPE(ctypes.c_uint64, ctypes.c_void_p)(address)

    def request(self, code: int, arg: int = 0) -> int:
        block = (ctypes.c_uint64 * 6)(code, arg, 0, 0, 0, 0)
        return int(self._call(ctypes.addressof(block)))

    @contextmanager
    def region(self, label: str) -> Iterator[None]:
        """Instrument and count the body; dump its profile labelled ``label``."""
        name = ctypes.create_string_buffer(label.encode("ascii"))
        self.request(CALLGRIND_START_INSTRUMENTATION)
        self.request(CALLGRIND_ZERO_STATS)
        try:
            yield
        finally:
            self.request(CALLGRIND_DUMP_STATS_AT, ctypes.addressof(name))
            self.request(CALLGRIND_STOP_INSTRUMENTATION)


def _controller(size: str) -> Callable[[Measure], None]:
    """perf_controller's replay: the adaptive inverse dynamics updated on a flight's states."""
    from perf_controller import recorded_flight

    from companion.controllers import make_controller

    _, states, refs, nominal = recorded_flight(CONTROLLER_UPDATES[size])

    def run(measure: Measure) -> None:
        ctrl = make_controller("inverse-dynamics", nominal, adaptive=True)
        update = ctrl.update
        with measure():
            for st, ref in zip(states, refs, strict=True):
                update(st, ref)
        if not ctrl.identifier.healthy:
            raise SystemExit("_counted.py: the identifier froze during the replay")

    return run


def _fly(controller: str) -> Callable[[str], Callable[[Measure], None]]:
    """perf_harness's flight (`sitl fly`): identification on, moderate turbulence, 30 % wrong."""

    def make(size: str) -> Callable[[Measure], None]:
        from sitl.harness import FlightConfig, run_flight

        cfg = FlightConfig(controller=controller, adaptive=True, duration_s=FLY_DURATION_S,
                           turbulence="moderate", param_error=0.3)  # fmt: skip

        def run(measure: Measure) -> None:
            with measure():
                run_flight(cfg)

        return run

    return make


def _sweep(size: str) -> Callable[[Measure], None]:
    """perf_sweep's smoke grid in one process: two adaptive inverse-dynamics flights."""
    from sitl.harness import FlightConfig
    from sitl.sweep import SweepSpec, run_sweep

    spec = SweepSpec(errors=SWEEP_ERRORS, controllers=("inverse-dynamics",), adaptive=(True,),
                     seeds=(0,), base=replace(FlightConfig(), duration_s=SWEEP_DURATION_S))  # fmt: skip

    def run(measure: Measure) -> None:
        with tempfile.TemporaryDirectory() as tmp, measure():
            run_sweep(spec, Path(tmp) / "sweep.jsonl", workers=1)

    return run


def _lockstep(size: str) -> Callable[[Measure], None]:
    """`sitl serve --lockstep` in this process, driven by perf_sitl_lockstep's client in a
    native subprocess (not counted), which stops it with SIGTERM after its periods."""
    from sitl.serve_cli import add_arguments, build_server

    def run(measure: Measure) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        parser = argparse.ArgumentParser()
        add_arguments(parser)
        args = parser.parse_args(["--lockstep", "--control-rate", str(CONTROL_RATE_HZ),
                                  "--mavlink", f"udpin:127.0.0.1:{port}", "--seed", "1"])  # fmt: skip
        server = build_server(args)
        server.open()
        previous = signal.signal(signal.SIGTERM, lambda signum, frame: server.stop())
        client = subprocess.Popen(
            [sys.executable, __file__, "--lockstep-client", str(port), str(os.getpid())]
        )
        gc.freeze()  # as `sitl serve` does before serving
        try:
            with measure():
                server.run()
        finally:
            signal.signal(signal.SIGTERM, previous)
            server.close()
            gc.unfreeze()
        if client.wait() != 0:
            raise SystemExit("_counted.py: the lock-step client failed")

    return run


def lockstep_client(port: int, server_pid: int) -> None:
    """Arm, switch to OFFBOARD, answer LOCKSTEP_PERIODS telemetry pairs, stop the server."""
    from perf_sitl_lockstep import Client, answer_periods, arm_offboard, hover_commands

    client = Client(port, CLIENT_REPLY_TIMEOUT_S)
    hover = hover_commands()
    arm_offboard(client, hover)
    answer_periods(client, LOCKSTEP_PERIODS, hover)
    os.kill(server_pid, signal.SIGTERM)


WORKLOADS: dict[str, Callable[[str], Callable[[Measure], None]]] = {
    "controller": _controller,
    "fly-inverse-dynamics": _fly("inverse-dynamics"),
    "fly-state-feedback": _fly("state-feedback"),
    "lockstep": _lockstep,
    "sweep": _sweep,
}
"""Each workload's maker: given the size ("full" or "smoke"), it prepares (not measured)
and returns the runner, which wraps its measured part in the ``measure`` it is given."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--count", action="store_true", help="one callgrind region per workload")
    mode.add_argument("--wall", type=int, metavar="REPEATS", help="time each workload natively")
    mode.add_argument("--lockstep-client", nargs=2, type=int, metavar=("PORT", "SERVER_PID"))
    parser.add_argument("--size", choices=sorted(CONTROLLER_UPDATES), default="full")
    parser.add_argument("--expect-root", type=Path, help="fail unless companion comes from here")
    parser.add_argument("workloads", nargs="*", metavar="WORKLOAD", help=", ".join(WORKLOADS))
    args = parser.parse_args(argv)
    unknown = [name for name in args.workloads if name not in WORKLOADS]
    if unknown:
        parser.error(f"unknown workload {unknown[0]}; one of {', '.join(WORKLOADS)}")
    if args.lockstep_client:
        lockstep_client(*args.lockstep_client)
        return 0
    import companion

    if args.expect_root is not None:
        origin = Path(companion.__file__).resolve().parent.parent
        if origin != args.expect_root.resolve():
            raise SystemExit(
                f"_counted.py: companion is imported from {origin}, not {args.expect_root}"
            )
    runners = {name: WORKLOADS[name](args.size) for name in args.workloads}
    if args.count:
        callgrind = Callgrind()
        for name, run in runners.items():
            run(lambda name=name: callgrind.region(name))
        return 0
    walls: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(args.wall):
        for name, run in runners.items():
            run(lambda name=name: _timed(walls[name]))
    print(json.dumps({"wall_s": walls}))
    return 0


@contextmanager
def _timed(into: list[float]) -> Iterator[None]:
    t0 = time.perf_counter()
    yield
    into.append(time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())

"""The ``sitl`` console script."""

from __future__ import annotations

from collections.abc import Sequence

from companion import process_env

process_env.prepare()

from companion.dispatch import dispatch  # noqa: E402 (after the environment is set)

COMMANDS = {
    "serve": ("sitl.serve_cli", "simulated PX4-like vehicle answering MAVLink on UDP"),
    "fly": ("sitl.fly_cli", "fly the companion's controllers against the plant in-process"),
    "sweep": ("sitl.sweep_cli", "parameter-error sweeps on a process pool or Dask"),
    "report": ("sitl.report_cli", "figures and claim table from a sweep"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl``."""
    return dispatch("sitl", "Simulated asymmetric quadcopter and its tools.", COMMANDS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

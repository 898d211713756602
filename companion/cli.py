"""The ``companion`` console script."""

from __future__ import annotations

from collections.abc import Sequence

from companion import process_env

process_env.prepare()

from companion.dispatch import dispatch  # noqa: E402 (after the environment is set)

COMMANDS = {
    "fly": ("companion.fly_cli", "fly a trajectory on a vehicle over MAVLink"),
    "demo": ("companion.demo_cli", "fly the figure-eight against the built-in SITL"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``companion``."""
    return dispatch("companion", "Adaptive-control companion for multirotors.", COMMANDS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

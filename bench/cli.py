"""The ``bench`` console script: the motor calibration rig and its virtual stand-in."""

from __future__ import annotations

from collections.abc import Sequence

from companion import process_env

process_env.prepare()

from companion.dispatch import dispatch  # noqa: E402 (after the environment is set)

COMMANDS = {
    "emulate": ("bench.emulate_cli", "serve a virtual rig on a pseudo-terminal"),
    "sensor-cal": ("bench.sensor_cal_cli", "calibrate the force sensors with known loads"),
    "sweep": ("bench.sweep_cli", "step every motor up and down, log every sample to CSV"),
    "fit": ("bench.fit_cli", "fit thrust curves from a sweep log, write vehicle and params"),
    "calibrate": ("bench.calibrate_cli", "sensor-cal, sweep, fit and write, in one go"),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``bench``."""
    return dispatch("bench", "Motor calibration bench (thrust rig over serial).", COMMANDS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

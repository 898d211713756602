"""The rig's real firmware in the loop: calibration accuracy, the watchdog, simulator speed.

The sketch (bench/firmware/thrust_rig.ino), built with Debian's AVR toolchain, runs on a
simulated ATmega2560 (simavr) with the virtual rig's physics. It prints:

- the worst thrust error over 1200-1900 us of a sensor calibration, sweep and fit against
  the firmware, and of the same flow against the Python rig (``bench emulate``), per motor;
  targets: <= 2 % each, and the two within 0.5 points. The firmware has no load changer,
  so its weights are placed by hands (``bench.hil.hands``); the Python rig runs the flow
  both so (the like-for-like comparison) and with its load changer;
- the watchdog: board seconds from the host's last line to the end of the first motor-off
  pulse, over repeated trials; target: 500 ms +- one 20 ms servo frame, in every trial;
- the simulated board's speed in CPU cycles per wall second.

The simulated board runs slower than real time when the machine is busy; the client times
its windows and ramps by the samples' board timestamps (its default, as ``bench calibrate``
does), so both flows get the same windows and ramps in board seconds with the same client.
``--smoke`` runs one motor, four calibration loads and one watchdog trial, the Python rigs'
flows at the same time as the firmware's.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np

from bench.board import WATCHDOG_S
from bench.client import Limits
from bench.hil.build import missing_tools
from bench.hil.hands import weights_asked
from bench.hil.raw import RawLink, watchdog_trial
from bench.hil.rig import FirmwareRig, FirmwareRigOptions
from bench.hil.timing import BoardWindows, open_slow_client
from bench.outputs import fit_rows
from bench.rig import RigOptions, VirtualRig
from bench.sensor_cal import DEFAULT_LOADS_G, run_sensor_cal
from bench.sweep import SweepSettings, read_log, run_sweep
from companion.vehicle import Vehicle, default_truth_path, load_vehicle

TARGET_REL = 0.02
SAME_FIT_POINTS = 0.5
SERVO_FRAME_S = 0.020
TIME_SCALE = 10.0
JUDGED_RANGE_US = (1200.0, 1900.0)
SMOKE_LOADS_G = (50.0, 150.0, 250.0, 350.0)
PYTHON_RIGS = {"hands": False, "load changer": True}
"""The Python rig's flows: the column each fills and whether the rig changes its loads."""


def calibrate(
    rig: FirmwareRig | VirtualRig,
    vehicle: Vehicle,
    windows: BoardWindows,
    step_us: int,
    motors: tuple[int, ...],
    loads_g: tuple[float, ...],
    stream_ms: int,
    csv_path: Path,
) -> dict[int, float]:
    """Sensor calibration, sweep and fit with weights placed by hands; per motor the worst
    relative thrust error over :data:`JUDGED_RANGE_US` (within the fit's usable range)."""

    def hands(prompt: str) -> None:
        asked, grams = weights_asked(prompt)
        if asked:
            rig.place_weights(grams)

    with open_slow_client(rig.port, Limits(slew_us_s=8000)) as client:
        client.stream(stream_ms)
        cal = run_sensor_cal(
            client, loads_g, windows.cal_settle_s, windows.cal_average_s, prompt=hands
        )
        settings = SweepSettings(
            pwm_step_us=step_us,
            settle_s=windows.settle_s,
            average_s=windows.average_s,
            tare_s=windows.tare_s,
            motors=motors,
        )
        run_sweep(client, cal, settings, csv_path)
    fits, _ = fit_rows(read_log(csv_path), vehicle)
    worst = {}
    for m, fit in fits.items():
        lo, hi = fit.usable_range_us
        grid = np.arange(max(lo, JUDGED_RANGE_US[0]), min(hi, JUDGED_RANGE_US[1]) + 0.5, 5.0)
        true = rig.truth.static_thrust_n(m, grid)
        worst[m] = float(np.max(np.abs(fit.thrust_n(grid) / true - 1)))
    return worst


def python_fit(
    vehicle: Vehicle,
    seed: int,
    supports_load: bool,
    flow: tuple[BoardWindows, int, tuple[int, ...], tuple[float, ...], int],
    tmp: Path,
) -> dict[int, float]:
    """:func:`calibrate`'s errors on a Python rig (``bench emulate``), with its load changer
    or without (its weights then placed by hands, as the firmware's)."""
    options = RigOptions(seed=seed, time_scale=TIME_SCALE, supports_load=supports_load)
    with VirtualRig(vehicle, options) as virtual:
        return calibrate(virtual, vehicle, *flow, tmp / f"py_{supports_load}.csv")


def main(argv: list[str] | None = None) -> int:
    """Print the figures with their targets."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--smoke", action="store_true", help="one motor, four loads, one watchdog trial"
    )
    parser.add_argument("--seed", type=int, default=1, help="seed of the rig")
    parser.add_argument("--trials", type=int, default=20, help="watchdog trials (full mode)")
    args = parser.parse_args(argv)
    reason = missing_tools()
    if reason is not None:
        print(f"perf_firmware: skipped: {reason}")
        return 0
    if args.smoke:
        motors, step_us, trials, loads_g = (1,), 200, 1, SMOKE_LOADS_G
        windows = BoardWindows()
    else:
        motors, step_us, trials, loads_g = (1, 2, 3, 4), 100, args.trials, DEFAULT_LOADS_G
        windows = BoardWindows(0.1, 0.2, 0.1, 0.2, 0.2)
    vehicle = load_vehicle(default_truth_path())
    started = time.monotonic()
    with (
        tempfile.TemporaryDirectory() as tmp,
        FirmwareRig(vehicle, FirmwareRigOptions(seed=args.seed, time_scale=TIME_SCALE)) as rig,
    ):
        print(f"firmware in the loop: {rig.elf.name} on a simulated {rig.board.name}")
        held_ms = 0
        with open_slow_client(rig.port) as c:
            held_ms = c.stream()
        flow = (windows, step_us, motors, loads_g, held_ms)
        # The calibration first, on a rig as fresh as the Python rigs: the watchdog trials
        # run motor 1 for seconds, which would leave its sensors' creep apart from theirs.
        python_flows = {
            hands: partial(python_fit, vehicle, args.seed, supports_load, flow, Path(tmp))
            for hands, supports_load in PYTHON_RIGS.items()
        }
        with ThreadPoolExecutor(len(python_flows)) as pool:
            # in smoke mode the Python rigs' flows run beside the firmware's (their windows
            # are board seconds, mostly waited out): the smoke takes one flow's time, not three
            beside = {h: pool.submit(f) for h, f in python_flows.items()} if args.smoke else {}
            fw = calibrate(rig, vehicle, *flow, Path(tmp) / "fw.csv")
            with RawLink(rig.port) as link:
                latencies = [watchdog_trial(rig, link).latency_s for _ in range(trials)]
            cycles_per_s = rig.speed_cycles_per_s()
            real_time = cycles_per_s / rig.board.f_cpu_hz
            py = {h: beside[h].result() if h in beside else f() for h, f in python_flows.items()}
    lo_ms = 1000 * (WATCHDOG_S - SERVO_FRAME_S)
    hi_ms = 1000 * (WATCHDOG_S + SERVO_FRAME_S)
    ms = 1000 * np.array(latencies)
    within = int(np.sum((ms >= lo_ms) & (ms <= hi_ms)))
    verdict = "PASS" if within == len(ms) else "FAIL"
    print(
        f"watchdog, host quiet -> motor-off pulse: {within} of {len(ms)} trials within "
        f"{lo_ms:.0f}..{hi_ms:.0f} ms of board time (min {ms.min():.1f}, "
        f"max {ms.max():.1f} ms) {verdict}"
    )
    print(
        f"stream: the board holds {held_ms} ms at 115200 baud; windows in board time: "
        f"settle {windows.settle_s} s, average {windows.average_s} s; step {step_us} us"
    )
    print(
        "max |fit/truth - 1| over 1200-1900 us; the Python rig with weights placed by hands"
        " (as the firmware's) and with its load changer"
    )
    print(
        f"motor   firmware (<= {100 * TARGET_REL:g} %)   python, hands   "
        f"difference (<= {SAME_FIT_POINTS} pts)   python, load changer"
    )
    for m in motors:
        diff = 100 * abs(fw[m] - py["hands"][m])
        fit_ok = "PASS" if fw[m] <= TARGET_REL else "FAIL"
        same_ok = "PASS" if diff <= SAME_FIT_POINTS else "FAIL"
        print(
            f"{m:>5}   {100 * fw[m]:6.2f} % {fit_ok}         {100 * py['hands'][m]:9.2f} %   "
            f"{diff:9.2f} pts {same_ok}           {100 * py['load changer'][m]:9.2f} %"
        )
    print(
        f"simulated board: {cycles_per_s / 1e6:.2f} M cycles per wall second over the run "
        f"({real_time:.2f} x real time) "
        f"[{time.monotonic() - started:.1f} s]"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

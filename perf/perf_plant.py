"""Benchmark: the SITL plant alone against the wall clock.

1 kHz physics with moderate Dryden turbulence (MIL-F-8785C, W20 = 30 kt) and a 3 m/s mean
wind, sensors with their default noise sampled at 250 Hz, the motor command changed at
250 Hz around the exact hover command (a small seeded dither, as a controller would send).
Prints the real-time factor and the cost per physics step against the target (>= 50x real
time on one core, i.e. < 20 us per step including wind and sensors). The figure judged is
from this process's CPU time in the fastest of ``--repeat`` identical seeded runs, because
the machine is shared with other jobs; the wall-clock factor is printed beside it.

Usage: python perf/perf_plant.py [--seconds N] [--smoke]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from companion.vehicle import default_truth_path, load_vehicle
from sitl.plant import Plant
from sitl.sensors import SensorConfig, Sensors
from sitl.wind import Wind, WindConfig

TARGET_REALTIME_FACTOR = 50.0
PHYSICS_RATE_HZ = 1000.0
CONTROL_RATE_HZ = 250.0
DITHER = 0.01
"""Normalised command dither around hover, so the command changes every control period."""


def run(seconds: float, seed: int = 0) -> dict[str, float]:
    """Fly ``seconds`` simulated seconds; return timings and a sanity figure."""
    vehicle = load_vehicle(default_truth_path())
    rng = np.random.default_rng(seed)
    wind_rng, sensor_rng, cmd_rng = rng.spawn(3)
    wind = Wind(WindConfig.preset("moderate", mean_speed_m_s=3.0), wind_rng)
    plant = Plant(vehicle, wind=wind, physics_rate_hz=PHYSICS_RATE_HZ)
    sensors = Sensors(SensorConfig(), sensor_rng)
    plant.reset(pos_nwu_m=(0.0, 0.0, 20.0), hovering=True)
    hover = plant.hover_command()
    steps_per_control = round(PHYSICS_RATE_HZ / CONTROL_RATE_HZ)
    control_period_s = 1.0 / CONTROL_RATE_HZ
    periods = round(seconds * CONTROL_RATE_HZ)
    dithers = cmd_rng.uniform(-DITHER, DITHER, size=(periods, 4))
    commands = [hover + d for d in dithers]
    n_meas = 0
    start = time.perf_counter()
    cpu_start = time.process_time()
    for k in range(periods):
        sensors.measure_plant(plant)
        n_meas += 1
        # one control period of physics with the period's command, as the harness and the
        # lock-step server drive the plant
        plant.advance(control_period_s, commands[k], True)
    cpu = time.process_time() - cpu_start
    wall = time.perf_counter() - start
    steps = periods * steps_per_control
    sim = steps / PHYSICS_RATE_HZ
    return {
        "simulated_s": sim,
        "wall_s": wall,
        "cpu_s": cpu,
        "steps": float(steps),
        "us_per_step": cpu / steps * 1e6,
        "realtime_factor": sim / cpu,
        "wall_realtime_factor": sim / wall,
        "measurements": float(n_meas),
        "final_height_m": float(plant.state.pos_nwu_m[2]),
        "wind_speed_m_s": float(np.linalg.norm(plant.wind_nwu_m_s)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--smoke", action="store_true", help="a 1 s run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--repeat", type=int, default=3, help="runs; the fastest is reported (shared machine)"
    )
    args = parser.parse_args(argv)
    seconds = 1.0 if args.smoke else args.seconds
    runs = [run(seconds, args.seed) for _ in range(max(1, args.repeat))]
    r = min(runs, key=lambda x: x["cpu_s"])
    if any(x["final_height_m"] != r["final_height_m"] for x in runs):
        print("runs with the same seed differ: the plant is not deterministic")
        return 1
    ok = r["realtime_factor"] >= TARGET_REALTIME_FACTOR
    print("plant benchmark: 1 kHz physics, moderate Dryden + 3 m/s mean wind, sensors at 250 Hz")
    print(f"  fastest of {len(runs)} identical seeded runs")
    print(
        f"  simulated {r['simulated_s']:.1f} s ({r['steps']:.0f} steps) in {r['cpu_s']:.3f} s"
        f" of this process's CPU time ({r['wall_s']:.3f} s wall)"
    )
    target_us = 1e6 / PHYSICS_RATE_HZ / TARGET_REALTIME_FACTOR
    print(f"  cost per physics step: {r['us_per_step']:.2f} us (target < {target_us:.1f} us)")
    print(
        f"  real-time factor (one core, CPU time): {r['realtime_factor']:.1f}x"
        f" (target >= {TARGET_REALTIME_FACTOR:.0f}x)  {'PASS' if ok else 'FAIL'}"
    )
    print(f"  real-time factor (wall clock, machine shared): {r['wall_realtime_factor']:.1f}x")
    print(f"  sanity: final height {r['final_height_m']:.2f} m, wind {r['wind_speed_m_s']:.2f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

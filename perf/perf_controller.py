"""Controller update cost: the default adaptive inverse dynamics (eq 9-13 plus the identifier's
per-period filtering, accumulation and RLS iterations). Target: <= 50 us median.

The states are physical: a harness flight (motor path, moderate turbulence, sensor noise,
nominal belief 30 % wrong) is recorded with the state the controller was given each period,
then a fresh controller of the same configuration is replayed on those states and timed per
update. The replay reproduces the flight's motor commands exactly (checked), and the
identifier must stay healthy throughout (a frozen identifier skips its work and would make
the figure meaningless). Median and 99th percentile are printed, and separately the cost of
the updates in which an RLS iteration ran.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import TYPE_CHECKING

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from companion.controllers import make_controller  # noqa: E402
from companion.state import VehicleState  # noqa: E402
from sitl.harness import (  # noqa: E402
    FlightConfig,
    MotorCommandMap,
    flight_nominal,
    flight_trajectory,
    run_flight,
)

if TYPE_CHECKING:
    from companion.control import TrajectoryPoint
    from companion.vehicle import Vehicle

TARGET_US = 50.0


def recorded_flight(
    n: int,
) -> tuple[dict[str, np.ndarray], list[VehicleState], list[TrajectoryPoint], Vehicle]:
    """A harness flight of ``n`` control periods (motor path, moderate turbulence, sensor
    noise, nominal 30 % wrong), recorded: its series, the states the controller was given,
    their references and the nominal belief (perf_compare's controller workload too)."""
    cfg = FlightConfig(controller="inverse-dynamics", adaptive=True, param_error=0.3,
                       turbulence="moderate", duration_s=n / 250.0, record=True, seed=0)  # fmt: skip
    series = run_flight(cfg).series
    assert series is not None
    traj = flight_trajectory(cfg)
    states = [
        VehicleState(float(t), pos, vel, eul, rate)
        for t, pos, vel, eul, rate in zip(
            series["t_s"], series["meas_pos_nwu_m"], series["meas_vel_nwu_m_s"],
            series["meas_euler_rad"], series["meas_rate_flu_rad_s"], strict=True,
        )
    ]  # fmt: skip
    return series, states, [traj.sample(s.t_s) for s in states], flight_nominal(cfg)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true", help="a very short run")
    args = parser.parse_args()
    n = 500 if args.smoke else 20000
    series, states, refs, nominal = recorded_flight(n)
    ctrl = make_controller("inverse-dynamics", nominal, adaptive=True)
    ident = ctrl.identifier
    times = []
    outs = []
    iteration_times = []
    unhealthy_at = None
    clock = time.perf_counter
    for st, ref in zip(states, refs, strict=True):
        before = ident.iterations
        t0 = clock()
        out = ctrl.update(st, ref)
        dt = clock() - t0
        times.append(dt)
        outs.append(out)
        if ident.iterations != before:
            iteration_times.append(dt)
        if unhealthy_at is None and not ident.healthy:
            unhealthy_at = st.t_s
    cmd_map = MotorCommandMap(nominal)
    replayed = np.array([cmd_map.commands(o.motor_thrust_n.tolist()) for o in outs])
    replay_diff = float(np.max(np.abs(replayed - series["motor_command"])))
    times_us = np.array(times) * 1e6
    median = float(statistics.median(times_us))
    p99 = float(np.percentile(times_us, 99))
    healthy = unhealthy_at is None
    print(f"  {n} updates on recorded states ({n / 250.0:.0f} s of flight); replay reproduces "
          f"the flight's motor commands: max difference {replay_diff:.1e}")  # fmt: skip
    print(f"  identifier healthy throughout: {healthy}"
          + ("" if healthy else f" (frozen at t = {unhealthy_at:.2f} s: {ident.reason})")
          + f"; {ident.iterations} RLS iterations, {ident.rejected} rejected")  # fmt: skip
    if iteration_times:
        print(f"  updates with an RLS iteration: median {statistics.median(iteration_times) * 1e6:.1f} us, "
              f"max {max(iteration_times) * 1e6:.1f} us")  # fmt: skip
    print(f"  controller update p99: {p99:.1f} us; mean {float(np.mean(times_us)):.1f} us")
    ok = median <= TARGET_US and healthy and replay_diff == 0.0
    print(f"adaptive inverse dynamics + identifier update median: {median:.1f} us "
          f"(target <= {TARGET_US:.0f} us) {'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0 if ok or args.smoke else 1


if __name__ == "__main__":
    sys.exit(main())

"""``sitl fly``: fly the companion's controllers against the plant in-process (no MAVLink)."""

from __future__ import annotations

import argparse
import json
import sys

from companion import arguments
from companion.controllers import CONTROLLER_NAMES
from companion.errors import CompanionError
from companion.evaluation import saturation_line
from companion.vehicle import PARAM_ERROR_TARGETS
from sitl.errors import SitlError
from sitl.harness import (
    OUTPUTS,
    STARTS,
    FlightConfig,
    run_flight,
)
from sitl.wind import PRESET_W20_KT

DESCRIPTION = (
    "Fly the figure-eight with the paper's controllers against the SITL plant in-process "
    "and print the tracking and identification errors."
)
DEPRECATED = {"--vehicle": "--nominal"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options mirror :class:`sitl.harness.FlightConfig`."""
    d = FlightConfig()
    parser.add_argument(
        "--controller", choices=CONTROLLER_NAMES, default=d.controller,
        help="inverse-dynamics (eq 9-13) or state-feedback (eq 14)",
    )  # fmt: skip
    parser.add_argument(
        "--adaptive", action=argparse.BooleanOptionalAction, default=d.adaptive,
        help="identify mass and inertia on-line",
    )  # fmt: skip
    parser.add_argument(
        "--param-error", type=arguments.param_error, default=d.param_error, metavar="E",
        help="relative error of the belief: nominal mass and inertia scaled by (1 + E), e.g. -0.4 or 0.8",
    )  # fmt: skip
    parser.add_argument(
        "--param-error-target", choices=PARAM_ERROR_TARGETS, default=d.param_error_target,
        help="which parameters --param-error scales",
    )  # fmt: skip
    parser.add_argument(
        "--output", choices=OUTPUTS, default=d.output,
        help="control path: motors (per-motor commands) or attitude (attitude and thrust)",
    )  # fmt: skip
    parser.add_argument(
        "--start", choices=STARTS, default=d.start,
        help="hover: airborne at the eight's start on the wrong belief; takeoff: from the "
        "ground as companion fly does, identifying during the climb",
    )  # fmt: skip
    parser.add_argument(
        "--duration",
        type=arguments.duration,
        default=d.duration_s,
        metavar="S",
        help="flight time, s",
    )
    parser.add_argument(
        "--turbulence", choices=sorted(PRESET_W20_KT), default=d.turbulence,
        help="Dryden turbulence level",
    )  # fmt: skip
    parser.add_argument(
        "--wind-speed", type=arguments.non_negative, default=d.wind_speed_m_s, metavar="M_S",
        help="mean wind speed, m/s",
    )  # fmt: skip
    parser.add_argument(
        "--sensor-noise", action=argparse.BooleanOptionalAction, default=d.sensor_noise,
        help="sensor noise and biases",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=arguments.seed, default=d.seed, help="seed of every random stream"
    )
    parser.add_argument(
        "--physics-rate", type=arguments.control_rate, default=d.physics_rate_hz, metavar="HZ",
        help="physics step rate, Hz",
    )  # fmt: skip
    parser.add_argument(
        "--control-rate", type=arguments.control_rate, default=d.control_rate_hz, metavar="HZ",
        help="control rate, Hz",
    )  # fmt: skip
    parser.add_argument(
        "--truth", default=None, metavar="FILE",
        help="truth vehicle file the plant flies (default: the shipped paper_truth)",
    )  # fmt: skip
    parser.add_argument(
        "--nominal", default=None, metavar="FILE",
        help="nominal vehicle file, the controller's belief (default: the shipped paper_nominal)",
    )  # fmt: skip
    parser.add_argument(
        "--size",
        type=arguments.distance,
        default=d.size_m,
        metavar="M",
        help="eight's extent north, m",
    )
    parser.add_argument(
        "--period",
        type=arguments.positive,
        default=d.period_s,
        metavar="S",
        help="one eight at speed, s",
    )
    parser.add_argument(
        "--altitude",
        type=arguments.distance,
        default=d.altitude_m,
        metavar="M",
        help="eight's height, m",
    )
    parser.add_argument(
        "--yaw-amplitude", type=arguments.finite, default=d.yaw_amplitude_rad, metavar="RAD",
        help="yaw swing of the eight, rad",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def config_from_args(args: argparse.Namespace) -> FlightConfig:
    """The :class:`FlightConfig` the options describe."""
    return FlightConfig(
        controller=args.controller,
        adaptive=args.adaptive,
        param_error=args.param_error,
        param_error_target=args.param_error_target,
        output=args.output,
        start=args.start,
        duration_s=args.duration,
        turbulence=args.turbulence,
        wind_speed_m_s=args.wind_speed,
        sensor_noise=args.sensor_noise,
        seed=args.seed,
        physics_rate_hz=args.physics_rate,
        control_rate_hz=args.control_rate,
        truth_path=args.truth,
        nominal_path=args.nominal,
        size_m=args.size,
        period_s=args.period,
        altitude_m=args.altitude,
        yaw_amplitude_rad=args.yaw_amplitude,
    )


def _human(summary: dict) -> str:
    ident, truth, err = summary["identified"], summary["truth"], summary["identification_error_pct"]
    cfg = summary["config"]
    lines = [
        f"{cfg['controller']} ({'adaptive' if cfg['adaptive'] else 'fixed'}), output {cfg['output']}, "
        f"param error {cfg['param_error']:+.0%} ({cfg['param_error_target']}), turbulence {cfg['turbulence']}",
        f"flew {summary['sim_s']:.1f} s in {summary['wall_s']:.2f} s "
        f"({summary['sim_s'] / max(summary['wall_s'], 1e-9):.1f}x real time)"
        + (
            f"; the first {summary['takeoff_s']:.1f} s a take-off, not in the error below"
            if summary.get("takeoff_s")
            else ""
        ),
        f"position error: RMS {summary['rms_position_error_m'] * 1000:.1f} mm, "
        f"max {summary['max_position_error_m'] * 1000:.1f} mm; "
        f"saturated {summary['saturation_fraction']:.1%} of periods",
        saturation_line(summary["saturation_s"]),
        f"mass: identified {ident['mass_kg']:.4f} kg, truth {truth['mass_kg']:.4f} kg "
        f"(error {err['mass']:.2f} %)",
        "inertia (kg m^2), identified | truth:",
    ]
    for row_i, row_t in zip(ident["inertia_kg_m2"], truth["inertia_kg_m2"], strict=True):
        lines.append(
            "  "
            + " ".join(f"{v:+.5f}" for v in row_i)
            + "  |  "
            + " ".join(f"{v:+.5f}" for v in row_t)
        )
    lines.append(
        f"inertia errors: principal max {err['principal_max']:.2f} %, products max "
        f"{err['product_max']:.1f} %, tensor norm {err['tensor_norm']:.2f} %"
        + ("" if summary["healthy"] else "; identifier frozen by a guard")
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Fly and print; 2 on a bad configuration."""
    try:
        result = run_flight(config_from_args(args))
    except (SitlError, CompanionError) as exc:
        print(f"sitl fly: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.summary))
    else:
        print(_human(result.summary))
    return 0

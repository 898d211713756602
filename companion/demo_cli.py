"""``companion demo``: the figure-eight against the built-in SITL, end to end over MAVLink.

It binds a loopback UDP port, starts ``sitl serve --lockstep`` as a subprocess pushing to
it, and flies the figure-eight with the adaptive inverse-dynamics controller on the motor
path, starting from the nominal vehicle with mass and inertia 30 % wrong. It prints the
tracking error and the identified parameters beside the truth. The truth file is read only
to print that comparison; the controller never sees it. With matplotlib installed it writes
plots of the trajectory and of the identification.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import CompanionError

os.environ.setdefault("MAVLINK20", "1")

from companion import arguments
from companion.controllers import CONTROLLER_NAMES

DESCRIPTION = (
    "Fly the paper's figure-eight with the adaptive inverse-dynamics controller against "
    "`sitl serve --lockstep` on loopback UDP, from a nominal vehicle 30 % wrong; print the "
    "tracking error and the identified versus true parameters; plot them."
)
READY_PREFIX = "sitl: ready"
READY_TIMEOUT_S = 60.0
EXIT_SITL_FAILED = 1
DEPRECATED = {"--vehicle": "--nominal", "--rate": "--control-rate", "--out": "--out-dir"}


def make_folder(path: Path) -> None:
    """Create the output folder (and its parents); a :class:`DemoError` naming it when it
    cannot be."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DemoError(f"cannot create {path}: {exc.strerror or exc}") from exc


class DemoError(CompanionError, RuntimeError):
    """The SITL could not be started."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``companion demo``."""
    parser.add_argument(
        "--param-error",
        type=arguments.param_error,
        default=0.3,
        metavar="E",
        help="relative error of the belief: its mass and inertia are (1+E) times the nominal "
        "file's",
    )
    parser.add_argument(
        "--controller",
        choices=CONTROLLER_NAMES,
        default="inverse-dynamics",
        help="inverse-dynamics (eq 9-13) or state-feedback (eq 14)",
    )
    parser.add_argument(
        "--adaptive",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="identify mass and inertia on-line and fly on the estimate",
    )
    parser.add_argument(
        "--output",
        choices=("motors", "attitude"),
        default="motors",
        help="control path: motors (HIL_ACTUATOR_CONTROLS) or attitude (SET_ATTITUDE_TARGET)",
    )
    parser.add_argument(
        "--duration",
        type=arguments.duration,
        metavar="S",
        help="trajectory time, s (default one eight)",
    )
    arguments.add_figure_eight(parser)
    parser.add_argument(
        "--nominal",
        metavar="FILE",
        help="nominal vehicle file, the controller's belief (default: the shipped paper_nominal)",
    )
    parser.add_argument(
        "--truth",
        metavar="FILE",
        help="truth vehicle file the SITL flies (default: the shipped paper_truth)",
    )
    parser.add_argument("--seed", type=arguments.seed, default=1, help="the SITL's random seed")
    parser.add_argument(
        "--turbulence",
        choices=("none", "light", "moderate", "severe"),
        default="none",
        help="Dryden turbulence level",
    )
    parser.add_argument(
        "--wind-speed",
        type=arguments.non_negative,
        default=0.0,
        metavar="M_S",
        help="mean wind speed, m/s",
    )
    parser.add_argument(
        "--sensor-noise",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the SITL's sensor noise and biases",
    )
    parser.add_argument(
        "--out-dir",
        default="companion-demo",
        metavar="DIR",
        help="folder for the flight log and the plots",
    )
    parser.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    from companion.fly_cli import add_motor_output_arguments, add_signing_argument

    add_motor_output_arguments(parser)
    add_signing_argument(parser)


def sitl_command(args: argparse.Namespace, port: int) -> list[str]:
    """The ``sitl serve --lockstep`` command line pushing to ``127.0.0.1:port``."""
    cmd = [
        sys.executable,
        "-m",
        "sitl.cli",
        "serve",
        "--lockstep",
        "--control-rate",
        f"{args.control_rate:g}",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--seed",
        str(args.seed),
        "--turbulence",
        args.turbulence,
        "--wind-speed",
        f"{args.wind_speed:g}",
    ]
    if args.truth:
        cmd += ["--truth", args.truth]
    if args.signing_key:
        cmd += ["--signing-key", args.signing_key]
    if not args.sensor_noise:
        cmd.append("--no-sensor-noise")
    return cmd


class SitlProcess:
    """``sitl serve`` as a child process; its output is drained so it never blocks."""

    def __init__(self, cmd: list[str]) -> None:
        self.cmd = cmd
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1
        )
        self.ready = threading.Event()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        threading.Thread(
            target=self._pump, args=(self.proc.stdout, self.stdout), daemon=True
        ).start()
        threading.Thread(
            target=self._pump, args=(self.proc.stderr, self.stderr), daemon=True
        ).start()

    def _pump(self, stream: Any, sink: list[str]) -> None:
        for line in stream:
            sink.append(line.rstrip("\n"))
            if line.startswith(READY_PREFIX):
                self.ready.set()

    def wait_ready(self, timeout_s: float) -> None:
        """Block until the ready line; :class:`DemoError` if it exits or takes too long."""
        end = time.monotonic() + timeout_s
        while not self.ready.wait(0.05):
            if self.proc.poll() is not None:
                time.sleep(0.1)  # let the pumps collect its last words
                raise DemoError(
                    f"sitl serve exited with {self.proc.returncode}: "
                    + " | ".join(self.stderr[-5:])
                )
            if time.monotonic() > end:
                raise DemoError(f"sitl serve not ready after {timeout_s:g} s")

    def stop(self) -> None:
        """Terminate it (SIGTERM, then SIGKILL)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


AIRBORNE_PHASES = ("takeoff", "trajectory", "hold", "landing")
PRINCIPAL = (("mass_kg", "mass"), ("Ixx_kg_m2", "Ixx"), ("Iyy_kg_m2", "Iyy"), ("Izz_kg_m2", "Izz"))
PRODUCTS = (("Ixy_kg_m2", "Ixy"), ("Ixz_kg_m2", "Ixz"), ("Iyz_kg_m2", "Iyz"))
SMOOTH_S = 0.5
"""The tracking plot's running RMS window (the raw error carries the sensor noise)."""
CLAIM_PCT = 1.0
"""The paper's claim for the mass and principal moments: within 1 %."""


def relative_errors_pct(rows: list[dict[str, str]], columns, truth: Any) -> dict[str, np.ndarray]:
    """|estimate - truth| / |truth| in % over ``rows`` for each (column, label) of ``columns``."""
    from companion.flightlog import table_columns

    ti = truth.inertia_kg_m2
    true = {
        "mass_kg": truth.mass_kg,
        "Ixx_kg_m2": ti[0, 0],
        "Iyy_kg_m2": ti[1, 1],
        "Izz_kg_m2": ti[2, 2],
        "Ixy_kg_m2": ti[0, 1],
        "Ixz_kg_m2": ti[0, 2],
        "Iyz_kg_m2": ti[1, 2],
    }
    est = table_columns(rows, [c for c, _ in columns])
    return {
        label: np.abs(est[:, k] - true[c]) / abs(true[c]) * 100.0
        for k, (c, label) in enumerate(columns)
    }


def write_plots(table_path: Path, out_dir: Path, truth: Any) -> list[str]:
    """Trajectory and identification plots from the flight's table; [] without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    from companion.flightlog import read_table, table_columns
    from companion.plotting import log_limits, positive_or_nan

    rows = [r for r in read_table(table_path) if r["phase"] in AIRBORNE_PHASES]
    if not rows:
        return []
    t = table_columns(rows, ["t_s"])[:, 0]
    pos = table_columns(rows, ["x_nwu_m", "y_nwu_m", "z_nwu_m"])
    ref = table_columns(rows, ["ref_x_nwu_m", "ref_y_nwu_m", "ref_z_nwu_m"])
    phases = [r["phase"] for r in rows]
    starts = [(t[k], p) for k, p in enumerate(phases) if k == 0 or phases[k - 1] != p]
    written = []

    def mark_phases(ax) -> None:
        for t0, phase in starts:
            ax.axvline(t0, color="0.6", lw=0.8, ls=":")
            ax.text(t0, 1.0, f" {phase}", transform=ax.get_xaxis_transform(), fontsize=7,
                    va="top", color="0.35")  # fmt: skip

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    # the reference as a wide light band under the flown line, so both stay visible
    ax1.plot(ref[:, 1], ref[:, 0], color="0.75", lw=5, solid_capstyle="round", label="reference")
    ax1.plot(pos[:, 1], pos[:, 0], "C0", lw=1, label="flown")
    ax1.set_xlabel("y west (m)")
    ax1.set_ylabel("x north (m)")
    ax1.invert_xaxis()
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(fontsize=8)
    ax1.set_title("figure-eight, NWU, seen from above", fontsize=10)
    error_mm = np.linalg.norm(pos - ref, axis=1) * 1000
    ax2.semilogy(t, positive_or_nan(error_mm), "C3", lw=0.6, alpha=0.35, label="each tick")
    window = max(1, int(SMOOTH_S * len(t) / max(t[-1] - t[0], 1e-9)))
    smooth = np.sqrt(np.convolve(error_mm**2, np.ones(window) / window, mode="same"))
    ax2.semilogy(t, positive_or_nan(smooth), "C3", lw=1.4, label=f"RMS over {SMOOTH_S:g} s")
    ax2.legend(fontsize=8, loc="upper right")
    mark_phases(ax2)
    ax2.set_xlabel("vehicle time (s)")
    ax2.set_ylabel("position error |p - p_ref| (mm)")
    ax2.set_title("tracking error, take-off to landing", fontsize=10)
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path = out_dir / "trajectory.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(str(path))

    principal = relative_errors_pct(rows, PRINCIPAL, truth)
    products = relative_errors_pct(rows, PRODUCTS, truth)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for ax, errors, title in (
        (axes[0], principal, "mass and principal moments"),
        (axes[1], products, "products of inertia"),
    ):
        for label, values in errors.items():
            ax.semilogy(t, positive_or_nan(values), lw=1.2, label=label)
        ax.axhline(CLAIM_PCT, color="k", lw=0.8, ls="--", label="1 % (the paper's claim)")
        mark_phases(ax)
        ax.set_xlabel("vehicle time (s)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    limits = log_limits([*principal.values(), *products.values()])
    if limits is not None:
        axes[0].set_ylim(*limits)
    axes[0].set_ylabel("|estimate - truth| / |truth| (%)")
    start_pct = principal["mass"][0]
    fig.suptitle(
        f"on-line identification from a belief {start_pct:.0f} % wrong: the estimate the "
        "controller flies", fontsize=11,
    )  # fmt: skip
    fig.tight_layout()
    path = out_dir / "identification.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(str(path))
    return written


def run(args: argparse.Namespace) -> int:
    """Entry point of ``companion demo``."""
    from companion.flightlog import FlightLog
    from companion.fly_cli import finite_or_none, flight_options, fly, link_signing, summary_lines
    from companion.link import Link
    from companion.vehicle import default_truth_path, load_vehicle

    try:
        truth = load_vehicle(args.truth or default_truth_path())
        signing = link_signing(args.signing_key)
    except CompanionError as exc:
        print(f"companion demo: {exc}", file=sys.stderr)
        return 1
    out_dir = Path(args.out_dir)
    try:
        make_folder(out_dir)
        log = FlightLog(out_dir / "flight", sim_time=True)
    except CompanionError as exc:
        print(f"companion demo: cannot write to {out_dir}: {exc}", file=sys.stderr)
        return 1
    try:
        link = Link("udpin:127.0.0.1:0", log=log, signing=signing)
    except CompanionError as exc:
        log.close()
        print(f"companion demo: {exc}", file=sys.stderr)
        return 1
    port = link.local_port
    assert port is not None
    sitl = SitlProcess(sitl_command(args, port))
    fly_args = flight_options(
        connect=f"udpin:127.0.0.1:{port}",
        baud=57600,
        controller=args.controller,
        adaptive=args.adaptive,
        output=args.output,
        nominal=args.nominal,
        param_error=args.param_error,
        duration=args.duration,
        size=args.size,
        period=args.period,
        altitude=args.altitude,
        control_rate=args.control_rate,
        motor_outputs=args.motor_outputs,
        motor_output_rate=args.motor_output_rate,
        lockstep=True,
        wait=30.0,
        stale_timeout=2.0,
        log=None,
        json=args.json,
    )
    try:
        sitl.wait_ready(READY_TIMEOUT_S)
        print(f"companion demo: {sitl.stdout[0] if sitl.stdout else 'sitl ready'}", file=sys.stderr)
        code, result = fly(fly_args, truth=truth, link=link)
    except DemoError as exc:
        print(f"companion demo: {exc}", file=sys.stderr)
        return EXIT_SITL_FAILED
    except CompanionError as exc:
        print(f"companion demo: {exc}", file=sys.stderr)
        return 1
    finally:
        sitl.stop()
        link.close()
        log.close()
    result["log"] = {"tlog": str(log.tlog_path), "csv": str(log.table_path)}
    result["sitl"] = {"command": sitl.cmd[1:], "output": sitl.stderr[-3:]}
    plots: list[str] = []
    if not args.no_plots:
        plots = write_plots(log.table_path, out_dir, truth)
    result["plots"] = plots
    if args.json:
        print(json.dumps(finite_or_none(result), allow_nan=False))
    else:
        print("\n".join(summary_lines(result)))
        print(f"flight log: {log.tlog_path} and {log.table_path}")
        if plots:
            print("plots: " + ", ".join(plots))
        elif not args.no_plots:
            print("plots: none (install matplotlib: pip install -e '.[plots]')")
    return code

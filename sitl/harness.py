"""In-process harness: the companion's controllers against the SITL plant, no MAVLink between.

:func:`run_flight` is a pure function of its :class:`FlightConfig` (apart from the wall time
it reports): the seed spawns independent streams for the wind and the sensors, so a flight
is reproduced exactly. Two starts (``FlightConfig.start``):

- ``hover``: the vehicle starts hovering at the figure-eight's start point on the wrong
  belief, holds 0.1 s, then flies the eight (as many laps as fit in the duration, then hovers
  at the end). The hardest start: the belief is wrong while the vehicle is already in the air.
- ``takeoff``: the vehicle rests on the ground below the start point and takes off as
  ``companion fly`` does (:class:`companion.takeoff.Takeoff`: off the ground on the nominal
  non-adaptive controller, then the flight law, identifying during the climb), then holds
  and flies the eight. The tracking error is measured over the hold and the eights only,
  as ``companion fly`` reports it.

The controller sees only what a companion would: sensor measurements turned into a
:class:`~companion.state.VehicleState` (position, velocity, Euler angles from the measured
quaternion, gyro rates). Output paths:

- ``motors``: the per-motor thrusts through the nominal vehicle's thrust curves
  (:func:`companion.control.normalized_motor_commands`) to the plant's motors;
- ``attitude``: the attitude target and the normalised collective thrust to the SITL's own
  PX4-like attitude loop (:class:`sitl.fc.FlightController`, configured with the truth vehicle
  file as the SITL does), which drives the motors. With ``motor_outputs`` ``pwm`` (PX4
  ACTUATOR_OUTPUT_STATUS, ArduPilot SERVO_OUTPUT_RAW) or ``rpm`` (ESC_STATUS) the flight
  controller's motor outputs are reported to the companion as over MAVLink, every
  ``1 / motor_output_rate_hz`` (a stream sends the newest output when its interval has
  passed) and ``motor_output_latency_s`` late, and paired with the states through
  :class:`companion.motor_outputs.MotorOutputAligner`, as ``companion fly`` does: the
  identifier estimates the whole rigid body from them (the lag model on for PWM, off for
  measured speeds). With ``none`` it estimates the mass only, from the companion's own
  thrust.

The tracking error is measured on the true position (not the noisy measurement).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion import frames
from companion.control import (
    SATURATION_AXES,
    Controller,
    MotorCommandMap,
    ParameterEstimate,
)
from companion.controllers import CONTROLLER_NAMES, make_controller
from companion.evaluation import identification_errors_pct
from companion.identification import IdentifierConfig, phi_from_parameters
from companion.motor_outputs import (
    KIND_PWM,
    KIND_RPM,
    identifier_for_motor_outputs,
)
from companion.state import VehicleState
from companion.takeoff import Takeoff
from companion.trajectory import FigureEight
from companion.vehicle import (
    PARAM_ERROR_TARGETS,
    Vehicle,
    VehicleFileError,
    default_nominal_path,
    default_truth_path,
    load_vehicle,
)
from sitl.attitude_path import AttitudePath
from sitl.errors import HarnessError
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation
from sitl.wind import PRESET_W20_KT, WindConfig

OUTPUTS = ("motors", "attitude")
MOTOR_OUTPUTS = ("none", KIND_PWM, KIND_RPM)
STARTS = ("hover", "takeoff")


P_OFFDIAG_ENTRIES = ((0, 1), (0, 5), (3, 5), (1, 2))
"""The off-diagonal entries of P a recorded flight keeps, as (row, column) of Phi's order."""

MEASURED_SERIES = ("meas_pos_nwu_m", "meas_vel_nwu_m_s", "meas_euler_rad", "meas_rate_flu_rad_s")
"""Series of a recorded flight with the state the controller was given (the VehicleState's
fields: measured position and velocity NWU, Euler angles, gyro rates FLU), so that a
controller can be replayed on exactly what it saw."""


@dataclass(frozen=True)
class FlightConfig:
    """One in-process flight (see the module docstring).

    Attributes:
        controller: "inverse-dynamics" or "state-feedback".
        adaptive: identify mass and inertia on-line and fly on them.
        param_error: the nominal belief's mass and inertia scaled by (1 + E).
        param_error_target: which parameter the error applies to: "all", "mass", "Ix",
            "Iy", "Iz" or "products" (the off-diagonal inertia entries).
        output: "motors" or "attitude" (see the module docstring).
        motor_outputs: on the attitude path, what the flight controller reports of its
            motors: "pwm", "rpm" or "none" (see the module docstring).
        motor_output_rate_hz: the motor-output stream's rate (at most the control rate).
        motor_output_latency_s: how much later than the states of the same instant the
            motor outputs reach the companion, s.
        start: "hover" or "takeoff" (see the module docstring).
        duration_s: simulated time of the hold and the eights, s (a take-off comes on top).
        turbulence: "none", "light", "moderate" or "severe" (MIL-F-8785C presets).
        wind_speed_m_s: mean wind at 20 ft (log profile), m/s.
        wind_heading_from_rad: where the mean wind blows from, rad clockwise from north.
        sensor_noise: realistic sensor noise and bias (False: ideal sensors).
        seed: seed of every random stream.
        physics_rate_hz: plant integration rate.
        control_rate_hz: controller rate (the measurement rate too).
        truth_path: the vehicle the plant flies (default: the shipped truth).
        nominal_path: the companion's belief before ``param_error`` (default: shipped nominal).
        size_m, period_s, altitude_m, yaw_amplitude_rad, ramp_s: the figure-eight.
        identifier: identifier settings for the adaptive controllers (None: defaults).
        record: keep the time series (``FlightResult.series``).
    """

    controller: str = "inverse-dynamics"
    adaptive: bool = True
    param_error: float = 0.0
    param_error_target: str = "all"
    output: str = "motors"
    motor_outputs: str = KIND_PWM
    motor_output_rate_hz: float = 250.0
    motor_output_latency_s: float = 0.0
    start: str = "hover"
    duration_s: float = 30.0
    turbulence: str = "none"
    wind_speed_m_s: float = 0.0
    wind_heading_from_rad: float = 0.0
    sensor_noise: bool = True
    seed: int = 0
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 250.0
    truth_path: str | None = None
    nominal_path: str | None = None
    size_m: float = 3.0
    period_s: float = 8.0
    altitude_m: float = 1.5
    yaw_amplitude_rad: float = 0.6
    ramp_s: float = 1.0
    identifier: IdentifierConfig | None = None
    record: bool = False

    def __post_init__(self) -> None:
        choices = (
            ("controller", CONTROLLER_NAMES), ("output", OUTPUTS),
            ("motor_outputs", MOTOR_OUTPUTS), ("start", STARTS),
            ("param_error_target", PARAM_ERROR_TARGETS), ("turbulence", sorted(PRESET_W20_KT)),
        )  # fmt: skip
        for name, allowed in choices:
            value = getattr(self, name)
            if value not in allowed:
                raise HarnessError(f"{name} must be one of {allowed}, got {value!r}")
        if not (math.isfinite(self.motor_output_rate_hz) and self.motor_output_rate_hz > 0):
            raise HarnessError(
                f"motor_output_rate_hz must be finite and > 0, got {self.motor_output_rate_hz}"
            )
        if not (math.isfinite(self.motor_output_latency_s) and self.motor_output_latency_s >= 0):
            raise HarnessError(
                f"motor_output_latency_s must be finite and >= 0, got {self.motor_output_latency_s}"
            )
        if not (math.isfinite(self.param_error) and self.param_error > -1.0):
            raise HarnessError(f"param_error must be finite and > -1, got {self.param_error}")
        for name in ("duration_s", "physics_rate_hz", "control_rate_hz", "period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise HarnessError(f"{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.wind_speed_m_s) and self.wind_speed_m_s >= 0):
            raise HarnessError(f"wind_speed_m_s must be finite and >= 0, got {self.wind_speed_m_s}")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise HarnessError(
                "physics_rate_hz must be an integer multiple of control_rate_hz "
                f"({self.physics_rate_hz} / {self.control_rate_hz})"
            )


@dataclass
class FlightResult:
    """What a flight gives.

    Attributes:
        summary: the JSON object of issue 3 part 6 (see :func:`run_flight`).
        series: the time series when ``record`` was set, else None: one row per control
            period; the truth (``pos_nwu_m``, ``vel_nwu_m_s``, ``euler_rad``, and
            ``wind_nwu_m_s`` at the vehicle) for evaluation, the reference, the identifier's
            Phi and P entries, the commands, and the measured state the controller was given
            (:data:`MEASURED_SERIES`).
    """

    summary: dict[str, Any]
    series: dict[str, np.ndarray] | None = field(default=None)


def _body(mass_kg: float, inertia_kg_m2: np.ndarray) -> dict[str, Any]:
    return {"mass_kg": float(mass_kg), "inertia_kg_m2": np.asarray(inertia_kg_m2).tolist()}


def _identified(ident: ParameterEstimate) -> dict[str, Any]:
    """The body of an estimate with what the identifier found of the actuation."""
    out = _body(ident.mass_kg, ident.inertia_kg_m2)
    if ident.com_offset_xy_flu_m is not None:
        out["com_offset_xy_flu_m"] = [float(v) for v in ident.com_offset_xy_flu_m]
    if ident.yaw_torque_per_thrust_m is not None:
        out["yaw_torque_per_thrust_m"] = float(ident.yaw_torque_per_thrust_m)
    if ident.k1_n_m_s2 is not None:
        out["k1_n_m_s2"] = float(ident.k1_n_m_s2)
    return out


def _config_echo(config: FlightConfig) -> dict[str, Any]:
    out = dataclasses.asdict(config)
    out["identifier"] = None if config.identifier is None else dataclasses.asdict(config.identifier)
    return out


def _laps(config: FlightConfig, hold_s: float) -> float:
    usable = config.duration_s - hold_s - config.ramp_s
    return float(max(1, math.ceil(usable / config.period_s - 1e-9)))


HOLD_S = 0.1
"""The hold at the start point before the eight (the paper's 0.1 s)."""


def flight_trajectory(config: FlightConfig) -> FigureEight:
    """The reference a flight of ``config`` follows: the hold, then as many eights as fit."""
    return FigureEight(
        size_m=config.size_m,
        period_s=config.period_s,
        altitude_m=config.altitude_m,
        yaw_amplitude_rad=config.yaw_amplitude_rad,
        hold_s=HOLD_S,
        ramp_s=config.ramp_s,
        laps=_laps(config, HOLD_S),
    )


def flight_nominal(config: FlightConfig) -> Vehicle:
    """The companion's belief in a flight of ``config`` (nominal file with the error)."""
    nominal = load_vehicle(config.nominal_path or default_nominal_path())
    try:
        return nominal.with_param_error(config.param_error, config.param_error_target)
    except VehicleFileError as exc:
        raise HarnessError(
            f"param_error {config.param_error} on {config.param_error_target} gives a "
            f"non-physical body: {exc}"
        ) from exc


def run_flight(config: FlightConfig) -> FlightResult:
    """Fly one configuration; return the summary (and the series when ``record``).

    The summary has ``rms_position_error_m`` and ``max_position_error_m`` (true position
    against the reference, over the hold and the eights), ``sim_s`` (a take-off included),
    ``takeoff_s`` (0 for a hover start), ``identification_start_s`` and
    ``mass_rows_start_s`` (when the identifier's regression and its mass rows began, on the
    series' clock: 0 at the hold's start, negative in a take-off; None for a non-adaptive
    controller), ``wall_s``, ``identified`` and
    ``truth`` (``mass_kg``, ``inertia_kg_m2`` 3x3), ``identification_error_pct`` (percent,
    see :func:`identification_errors_pct`; for a non-adaptive controller, of the belief it flew on),
    ``saturation_fraction`` (share of control periods with a motor at a limit),
    ``saturation_s`` (seconds, per axis of :data:`companion.control.SATURATION_AXES`, in
    which the motors could not deliver that axis of the requested wrench), ``overruns``
    (always 0 in-process), ``healthy`` (the identifier's flag) and ``config`` (the echo).
    """
    wall0 = time.perf_counter()
    truth = load_vehicle(config.truth_path or default_truth_path())
    nominal = flight_nominal(config)
    traj = flight_trajectory(config)
    ref0 = traj.sample(0.0)
    airborne = config.start == "hover"
    ground = (float(ref0.pos_nwu_m[0]), float(ref0.pos_nwu_m[1]), 0.0)
    sim = Simulation(
        truth,
        physics_rate_hz=config.physics_rate_hz,
        wind_config=WindConfig.preset(
            config.turbulence, config.wind_speed_m_s, config.wind_heading_from_rad
        ),
        sensor_config=SensorConfig() if config.sensor_noise else SensorConfig.ideal(),
        seed=config.seed,
        start_airborne=airborne,
        start_pos_nwu_m=tuple(ref0.pos_nwu_m) if airborne else ground,
        start_yaw_rad=ref0.yaw_rad,
    )
    plant = sim.plant
    sensors = sim.sensors

    options: dict[str, Any] = {}
    reported = config.output == "attitude" and config.motor_outputs != "none"
    if config.adaptive:
        options["mass_only"] = config.output == "attitude" and not reported
        options["applied_input"] = reported
        ident_cfg = config.identifier or IdentifierConfig()
        if reported:
            ident_cfg = identifier_for_motor_outputs(ident_cfg, config.motor_outputs)
        if config.identifier is not None or reported:
            options["identifier"] = ident_cfg
    ctrl: Controller = make_controller(config.controller, nominal, config.adaptive, **options)
    attitude = (
        AttitudePath(
            sim.fc,
            nominal,
            config.motor_outputs,
            config.motor_output_rate_hz,
            config.motor_output_latency_s,
        )
        if config.output == "attitude"
        else None
    )
    observe = attitude.observe if attitude is not None and config.adaptive else None

    dt = 1.0 / config.control_rate_hz
    steps = round(config.duration_s * config.control_rate_hz)
    takeoff = None
    takeoff_steps = 0
    if not airborne:
        takeoff = Takeoff.plan(np.array(ground), ref0.yaw_rad, ref0)
        takeoff_steps = math.ceil(takeoff.duration_s * config.control_rate_hz - 1e-9)
        climb_update = make_controller(config.controller, nominal, False).update
    t_traj0 = takeoff_steps * dt
    sq_err = 0.0
    max_err = 0.0
    saturated_steps = 0
    roll_steps = pitch_steps = yaw_steps = thrust_steps = 0
    rec: dict[str, list[Any]] | None = None
    if config.record:
        rec = {k: [] for k in ("t_s", "ref_pos_nwu_m", "pos_nwu_m", "vel_nwu_m_s",
                                "wind_nwu_m_s", "euler_rad", "phi",
                                "P_diag", "P_offdiag", "saturated", "motor_command", "healthy",
                                *MEASURED_SERIES)}  # fmt: skip
    motor_map = MotorCommandMap(nominal)
    measure_flat = sensors.measure_plant_flat
    euler_of = frames.euler_from_unit_quat
    plant_inputs = plant.measurement_inputs
    sample = traj.sample
    flight_update = ctrl.update
    update = flight_update if takeoff is None else climb_update
    commands = motor_map.commands
    advance = plant.advance
    isfinite = math.isfinite
    for k in range(takeoff_steps + steps):
        t = k * dt
        in_takeoff = k < takeoff_steps
        # the true position (for the tracking error) from the plant's own floats
        inputs = plant_inputs()
        tx, ty, tz = inputs[7:10]
        meas = measure_flat(plant, inputs[0])
        # (gyro, accel, pos, vel, quat): the state's four vectors as views of one array
        m = meas.flat
        v = np.array((*m[6:12], *euler_of(*m[12:16]), *m[0:3]))
        state = VehicleState(t, v[0:3], v[3:6], v[6:9], v[9:12])
        # off the ground on the nominal law, then the flight law identifies the climb
        if update is not flight_update and takeoff.flight_law_takes_over(t, state.pos_nwu_m):
            update = flight_update
        ref = takeoff.sample(t) if in_takeoff else sample(t - t_traj0)
        if observe is not None and update is flight_update:
            # the flight law identifies from the reports, as it would from its own commands
            observe(ctrl, t, state)
        out = update(state, ref)
        rx, ry, rz = ref.flat_nwu[0:3].tolist()
        if not in_takeoff:
            err2 = (tx - rx) ** 2 + (ty - ry) ** 2 + (tz - rz) ** 2
            sq_err += err2
            if err2 > max_err:
                max_err = err2
            s0, s1, s2, s3 = out.saturated.tolist()
            if s0 or s1 or s2 or s3:
                saturated_steps += 1
                a0, a1, a2, a3 = out.saturated_axes.tolist()
                roll_steps += a0
                pitch_steps += a1
                yaw_steps += a2
                thrust_steps += a3
        if attitude is None:
            cmd = commands(out.floats[3:7])
        else:
            cmd = attitude.command(t, out, meas, state).tolist()
            attitude.report(t, cmd, plant.omega_rad_s)
        if rec is not None:
            true_state = plant.state
            ident = ctrl.identified()
            p = ident.covariance if ident.covariance is not None else np.full((7, 7), np.nan)
            rec["t_s"].append(t - t_traj0)
            rec["ref_pos_nwu_m"].append(ref.pos_nwu_m)
            rec["pos_nwu_m"].append(true_state.pos_nwu_m)
            rec["vel_nwu_m_s"].append(true_state.vel_nwu_m_s)
            rec["wind_nwu_m_s"].append(plant.wind_nwu_m_s)
            rec["euler_rad"].append(frames.euler_from_quat(true_state.quat_nwu_flu))
            rec["phi"].append(phi_from_parameters(ident.mass_kg, ident.inertia_kg_m2))
            rec["P_diag"].append(np.diag(p).copy())
            rec["P_offdiag"].append(np.array([p[i, j] for i, j in P_OFFDIAG_ENTRIES]))
            rec["saturated"].append(out.saturated.copy())
            rec["motor_command"].append(np.asarray(cmd, dtype=float))
            rec["healthy"].append(ident.healthy)
            rec["meas_pos_nwu_m"].append(state.pos_nwu_m.copy())
            rec["meas_vel_nwu_m_s"].append(state.vel_nwu_m_s.copy())
            rec["meas_euler_rad"].append(state.euler_rad.copy())
            rec["meas_rate_flu_rad_s"].append(state.rate_flu_rad_s.copy())
        c0, c1, c2, c3 = cmd
        if not (isfinite(c0) and isfinite(c1) and isfinite(c2) and isfinite(c3)):
            raise HarnessError(f"the controller produced a non-finite command at t = {t:.3f} s")
        advance(dt, np.array(cmd), True)
    max_err = math.sqrt(max_err)

    ident = ctrl.identified()
    identifier = ctrl.identifier
    starts = [None, None] if identifier is None else [
        identifier.regression_start_s, identifier.mass_rows_start_s
    ]  # fmt: skip
    start, mass_start = (None if t is None else t - t_traj0 for t in starts)
    summary: dict[str, Any] = {
        "rms_position_error_m": math.sqrt(sq_err / max(steps, 1)),
        "max_position_error_m": max_err,
        "sim_s": (takeoff_steps + steps) * dt,
        "takeoff_s": t_traj0,
        "identification_start_s": start,
        "mass_rows_start_s": mass_start,
        "wall_s": time.perf_counter() - wall0,
        "identified": _identified(ident),
        "truth": _body(truth.mass_kg, truth.inertia_kg_m2),
        "identification_error_pct": identification_errors_pct(
            ident.mass_kg, ident.inertia_kg_m2, truth.mass_kg, truth.inertia_kg_m2
        ),
        "saturation_fraction": saturated_steps / max(steps, 1),
        "saturation_s": dict(
            zip(
                SATURATION_AXES,
                (n * dt for n in (roll_steps, pitch_steps, yaw_steps, thrust_steps)),
                strict=True,
            )
        ),
        "overruns": 0,
        "healthy": bool(ident.healthy),
        "config": _config_echo(config),
    }
    series = None
    if rec is not None:
        series = {k: np.array(v) for k, v in rec.items()}
    return FlightResult(summary=summary, series=series)

"""The simulated vehicle, assembled once: plant, wind, sensors and flight controller.

:class:`Simulation` is pure (no I/O, no clock): it puts the truth vehicle's plant, the wind,
the sensors and the PX4-like flight controller of :mod:`sitl.fc` on one integer tick clock,
with every random stream spawned from one seed. The MAVLink server (:mod:`sitl.server`)
advances it tick by tick; the in-process harness (:mod:`sitl.harness`) drives its plant
directly with the companion's commands (or through its flight controller).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from companion.vehicle import Vehicle
from sitl.errors import SimulationError
from sitl.fc import FlightController
from sitl.plant import Plant
from sitl.sensors import Measurement, SensorConfig, Sensors
from sitl.wind import Wind, WindConfig

DEFAULT_FC_RATE_HZ = 250.0
"""The flight controller's loop rate: PX4 runs its rate loop at the gyro rate, which is
250 Hz in PX4's own lock-step simulation."""
DEFAULT_PHYSICS_RATE_HZ = 1000.0
"""The plant's integration rate, Hz."""


class Simulation:
    """Plant, wind, sensors and flight controller on one tick clock; no I/O.

    One tick is one physics step (1 / physics_rate_hz). The flight controller runs every
    ``fc_every`` ticks on a fresh measurement, and its motor command is held in between.

    Args:
        vehicle: the truth vehicle; the flight controller is configured from it too.
        physics_rate_hz: plant integration rate.
        fc_rate_hz: flight-controller loop rate (rounded to a whole number of ticks).
        wind_config: mean wind and turbulence; None (or still air) for no wind model.
        sensor_config: sensor noise; None for the realistic default.
        seed: seeds every random stream (wind, each sensor) through one Generator.
        start_airborne: start hovering, armed, in Hold (at ``start_altitude_m`` above the
            origin unless ``start_pos_nwu_m`` says where).
        start_pos_nwu_m: where the vehicle starts (NWU, m), facing ``start_yaw_rad``; None:
            the origin (on the ground) or ``start_altitude_m`` above it (airborne).
        fc_params: flight-controller parameter overrides.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ,
        fc_rate_hz: float = DEFAULT_FC_RATE_HZ,
        wind_config: WindConfig | None = None,
        sensor_config: SensorConfig | None = None,
        seed: int = 0,
        start_airborne: bool = False,
        start_altitude_m: float = 2.0,
        start_pos_nwu_m: Sequence[float] | None = None,
        start_yaw_rad: float = 0.0,
        fc_params: dict[str, float] | None = None,
    ) -> None:
        if not (math.isfinite(fc_rate_hz) and fc_rate_hz > 0.0):
            raise SimulationError(f"fc_rate_hz must be finite and > 0, got {fc_rate_hz}")
        root = np.random.default_rng(seed)
        wind_rng, sensor_rng = root.spawn(2)
        wind = None
        if wind_config is not None and (
            wind_config.turbulent or wind_config.friction_velocity_m_s > 0.0
        ):
            wind = Wind(wind_config, wind_rng)
        self.vehicle = vehicle
        self.plant = Plant(vehicle, wind, physics_rate_hz)
        self.sensors = Sensors(
            sensor_config if sensor_config is not None else SensorConfig(), sensor_rng
        )
        self.fc = FlightController(vehicle, fc_params)
        self.physics_rate_hz = float(physics_rate_hz)
        self.fc_every = max(1, round(self.physics_rate_hz / fc_rate_hz))
        self.tick = 0
        self._us_per_tick = 1e6 / self.physics_rate_hz
        self._meas: Measurement | None = None
        self._meas_tick = -1
        self._cmd: list[float] = [0.0] * 4
        self._cmd_tick = 0
        if start_pos_nwu_m is not None:
            pos = tuple(float(v) for v in start_pos_nwu_m)
            self.plant.reset(pos, float(start_yaw_rad), hovering=start_airborne)
        elif start_airborne:
            if not (math.isfinite(start_altitude_m) and start_altitude_m > 0.0):
                raise SimulationError(f"start altitude must be > 0 m, got {start_altitude_m}")
            self.plant.reset((0.0, 0.0, float(start_altitude_m)), hovering=True)
        if start_airborne:
            self.fc.start_airborne(0.0)

    @property
    def t_s(self) -> float:
        """Simulated time, s since boot."""
        return self.tick / self.physics_rate_hz

    @property
    def t_us(self) -> int:
        """Simulated time, whole microseconds since boot."""
        return round(self.tick * self._us_per_tick)

    def ticks_for(self, duration_s: float) -> int:
        """Whole physics ticks in ``duration_s`` (at least 1)."""
        return max(1, round(duration_s * self.physics_rate_hz))

    def measurement(self) -> Measurement:
        """The sensors' sample at the current tick (drawn once per tick, then reused)."""
        if self._meas_tick != self.tick or self._meas is None:
            # the plant's state read in place, stamped with the exact tick clock
            self._meas = self.sensors.measure_plant_flat(
                self.plant, self.tick / self.physics_rate_hz
            )
            self._meas_tick = self.tick
        return self._meas

    def advance(self, ticks: int) -> None:
        """Run ``ticks`` physics steps, with a flight-controller cycle every ``fc_every``.

        The plant runs the steps between two controller cycles in one call (the motor
        command is held over them), the same numbers as stepping it tick by tick.
        """
        plant_steps = self.plant.advance_steps
        fc = self.fc
        every = self.fc_every
        rate = self.physics_rate_hz
        tick = self.tick
        end = tick + ticks
        while tick < end:
            phase = tick % every
            if phase == 0:
                self.tick = tick
                self._cmd = fc.update(tick / rate, self.measurement())
                self._cmd_tick = tick
            n = min(end - tick, every - phase)
            plant_steps(n, self._cmd, fc.armed)
            tick += n
        self.tick = tick

    @property
    def motor_command(self) -> list[float]:
        """The normalised motor command the plant is getting now."""
        return self._cmd

    @property
    def motor_command_t_us(self) -> int:
        """When the mixer wrote :attr:`motor_command` (its flight-controller cycle), us since
        boot: what PX4 stamps actuator_outputs with."""
        return round(self._cmd_tick * self._us_per_tick)

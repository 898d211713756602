"""What the flight controller measures of the plant: IMU, position, velocity and attitude.

Pure core: :meth:`Sensors.measure` takes the time and the true state and returns a noisy
:class:`Measurement`; it is called only when a measurement is wanted (e.g. 250 Hz), not at
every physics step. Every sensor draws from its own random stream, spawned from the Generator
passed in, so turning one sensor's noise on or off leaves the others' sequences unchanged.

Models (all per sample; set a figure to 0 to switch that part off, or use
:meth:`SensorConfig.ideal`):
- gyro, body FLU: true rate + bias + white noise. The bias starts at a random turn-on value
  (the residual after the boot calibration) and random-walks with ``gyro_bias_walk``
  (rad/s per sqrt(s), over the time between measurements);
- accelerometer, body FLU: true specific force + bias + white noise, the bias as the gyro's;
- position and velocity, NWU: truth + white noise, like a motion-capture system (or a GPS
  with larger figures);
- attitude: the true quaternion turned by a small random body-frame rotation vector.

Default figures: an MPU-6000-class IMU in a flying airframe at 250 Hz (gyro noise 0.003 rad/s,
about 0.17 deg/s with vibration; accelerometer 0.05 m/s^2, about 400 ug/sqrt(Hz) over a
125 Hz band), motion-capture position 2 mm, velocity 1.5 cm/s, attitude 0.2 deg per axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from sitl.errors import SensorError
from sitl.plant import Plant, PlantState

NOISE_BLOCK_SAMPLES = 1024
_SMALL_HALF_ANGLE_RAD = 0.005
_STREAMS = ("gyro", "accel", "position", "velocity", "attitude")


@dataclass(frozen=True)
class SensorConfig:
    """Noise and bias figures; the default is a realistic IMU with motion capture.

    Attributes:
        gyro_noise_rad_s: white noise std per sample, rad/s.
        gyro_bias_rad_s: std of the turn-on bias per axis, rad/s.
        gyro_bias_walk_rad_s_sqrt_s: bias random walk, rad/s per sqrt(s).
        accel_noise_m_s2: white noise std per sample, m/s^2.
        accel_bias_m_s2: std of the turn-on bias per axis, m/s^2.
        accel_bias_walk_m_s2_sqrt_s: bias random walk, m/s^2 per sqrt(s).
        position_noise_m: std per axis and sample, m.
        velocity_noise_m_s: std per axis and sample, m/s.
        attitude_noise_rad: std of the small rotation per body axis and sample, rad.
    """

    gyro_noise_rad_s: float = 0.003
    gyro_bias_rad_s: float = 0.002
    gyro_bias_walk_rad_s_sqrt_s: float = 4e-5
    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: float = 0.05
    accel_bias_walk_m_s2_sqrt_s: float = 0.006
    position_noise_m: float = 0.002
    velocity_noise_m_s: float = 0.015
    attitude_noise_rad: float = math.radians(0.2)

    def __post_init__(self) -> None:
        for f in fields(self):
            name, value = f.name, getattr(self, f.name)
            v = float(value)
            if not (math.isfinite(v) and v >= 0.0):
                raise SensorError(f"{name} must be finite and >= 0, got {value!r}")

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Every sensor exact: no noise, no bias."""
        return cls(**{name: 0.0 for name in cls.__dataclass_fields__})


@dataclass(slots=True)
class Measurement:
    """One sample of every sensor (a value type: never changed after construction).

    Attributes:
        t_s: the simulator's time of the sample, s.
        gyro_flu_rad_s: measured body rates, FLU.
        accel_flu_m_s2: measured specific force, FLU (about +g on z at rest).
        pos_nwu_m: measured position, NWU.
        vel_nwu_m_s: measured velocity, NWU.
        quat_nwu_flu: measured attitude (w, x, y, z), unit.
    """

    t_s: float
    gyro_flu_rad_s: np.ndarray
    accel_flu_m_s2: np.ndarray
    pos_nwu_m: np.ndarray
    vel_nwu_m_s: np.ndarray
    quat_nwu_flu: np.ndarray

    @classmethod
    def from_flat(cls, t_s: float, flat: Sequence[float]) -> Measurement:
        """The measurement of ``flat`` = (gyro FLU x3, accel FLU x3, pos NWU x3, vel NWU x3,
        quat x4): the fast constructor, one array and five views of it (far cheaper than
        five small arrays)."""
        a = np.array(flat, dtype=float)
        return cls(t_s, a[0:3], a[3:6], a[6:9], a[9:12], a[12:16])


class FlatMeasurement:
    """A :class:`Measurement` held as plain floats, with the same attributes; the arrays
    are made when one is first read.

    ``flat`` is (gyro FLU x3, accel FLU x3, pos NWU x3, vel NWU x3, quat x4), the numbers the
    arrays would hold. For consumers that want floats anyway (the SITL server and its
    flight controller read ``flat`` directly and never build the arrays).
    """

    __slots__ = ("_arrays", "flat", "t_s")

    def __init__(self, t_s: float, flat: list[float]) -> None:
        self.t_s = t_s
        self.flat = flat
        self._arrays: Measurement | None = None

    def _measurement(self) -> Measurement:
        arrays = self._arrays
        if arrays is None:
            arrays = self._arrays = Measurement.from_flat(self.t_s, self.flat)
        return arrays

    @property
    def gyro_flu_rad_s(self) -> np.ndarray:
        """Measured body rates, FLU rad/s."""
        return self._measurement().gyro_flu_rad_s

    @property
    def accel_flu_m_s2(self) -> np.ndarray:
        """Measured specific force, FLU m/s^2."""
        return self._measurement().accel_flu_m_s2

    @property
    def pos_nwu_m(self) -> np.ndarray:
        """Measured position, NWU m."""
        return self._measurement().pos_nwu_m

    @property
    def vel_nwu_m_s(self) -> np.ndarray:
        """Measured velocity, NWU m/s."""
        return self._measurement().vel_nwu_m_s

    @property
    def quat_nwu_flu(self) -> np.ndarray:
        """Measured attitude (w, x, y, z), unit."""
        return self._measurement().quat_nwu_flu


def _floats(value: Sequence[float] | np.ndarray, size: int, name: str) -> list[float]:
    try:
        out = value.tolist()  # type: ignore[union-attr]
    except AttributeError:
        out = [float(v) for v in value]
    if len(out) != size:
        raise SensorError(f"{name} must have {size} components, got {out}")
    return out


class Sensors:
    """Noisy, biased measurements of the plant (see the module docstring).

    Args:
        config: noise and bias figures.
        rng: parent Generator; each sensor gets its own stream spawned from it.
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        gyro_rng, accel_rng, pos_rng, vel_rng, att_rng = rng.spawn(len(_STREAMS))
        c = config
        # turn-on biases come first in their sensor's stream, then rows of
        # (bias walk x3, white noise x3) per sample
        self._gyro_bias = tuple((c.gyro_bias_rad_s * gyro_rng.standard_normal(3)).tolist())
        self._accel_bias = tuple((c.accel_bias_m_s2 * accel_rng.standard_normal(3)).tolist())
        # each stream is drawn in blocks of rows, one row per sample and stream, scaled by
        # (bias walk x3, white noise x3) for the IMU, the noise for the others
        self._streams = (gyro_rng, accel_rng, pos_rng, vel_rng, att_rng)
        self._scales = (
            np.array([c.gyro_bias_walk_rad_s_sqrt_s] * 3 + [c.gyro_noise_rad_s] * 3),
            np.array([c.accel_bias_walk_m_s2_sqrt_s] * 3 + [c.accel_noise_m_s2] * 3),
            np.full(3, c.position_noise_m),
            np.full(3, c.velocity_noise_m_s),
            np.full(3, 0.5 * c.attitude_noise_rad),
        )
        self._attitude_noise = c.attitude_noise_rad > 0.0
        self._attitude_exact = 0.5 * c.attitude_noise_rad > _SMALL_HALF_ANGLE_RAD
        self._rows: list[list[float]] = []
        self._i = NOISE_BLOCK_SAMPLES
        self._last_t: float | None = None

    @property
    def gyro_bias_flu_rad_s(self) -> np.ndarray:
        """The gyro's true bias now, FLU rad/s."""
        return np.array(self._gyro_bias)

    @property
    def accel_bias_flu_m_s2(self) -> np.ndarray:
        """The accelerometer's true bias now, FLU m/s^2."""
        return np.array(self._accel_bias)

    def measure(
        self, t_s: float, state: PlantState, specific_force_flu_m_s2: np.ndarray
    ) -> Measurement:
        """Sample every sensor at time ``t_s`` (s, not decreasing) from the true state."""
        try:
            gx, gy, gz = state.rate_flu_rad_s.tolist()  # type: ignore[union-attr]
            fx, fy, fz = specific_force_flu_m_s2.tolist()  # type: ignore[union-attr]
            px, py, pz = state.pos_nwu_m.tolist()  # type: ignore[union-attr]
            vx, vy, vz = state.vel_nwu_m_s.tolist()  # type: ignore[union-attr]
            qw, qx, qy, qz = state.quat_nwu_flu.tolist()  # type: ignore[union-attr]
        except (AttributeError, ValueError):
            # not numpy arrays of the right sizes: convert, or say which entry is wrong
            gx, gy, gz = _floats(state.rate_flu_rad_s, 3, "state.rate_flu_rad_s")
            fx, fy, fz = _floats(specific_force_flu_m_s2, 3, "specific_force_flu_m_s2")
            px, py, pz = _floats(state.pos_nwu_m, 3, "state.pos_nwu_m")
            vx, vy, vz = _floats(state.vel_nwu_m_s, 3, "state.vel_nwu_m_s")
            qw, qx, qy, qz = _floats(state.quat_nwu_flu, 4, "state.quat_nwu_flu")
        return self._measure(
            float(t_s), gx, gy, gz, fx, fy, fz, px, py, pz, vx, vy, vz, qw, qx, qy, qz
        )

    def measure_plant(self, plant: Plant, t_s: float | None = None) -> Measurement:
        """:meth:`measure` of a plant, without copying its state first.

        The same numbers as ``measure(t, plant.state, plant.specific_force_flu_m_s2)`` at a
        fraction of the cost (no intermediate arrays), with ``t`` the plant's own time or
        ``t_s`` when given (a caller with an exact tick clock, s).
        """
        inputs = plant.measurement_inputs()
        t = inputs[0] if t_s is None else float(t_s)
        return Measurement.from_flat(t, self._measure_flat(t, *inputs[1:]))

    def measure_plant_flat(self, plant: Plant, t_s: float) -> FlatMeasurement:
        """:meth:`measure_plant` at time ``t_s`` (s) as a :class:`FlatMeasurement`.

        The same numbers and the same random draws; the arrays are only made if read.
        """
        inputs = plant.measurement_inputs()
        t = float(t_s)
        return FlatMeasurement(t, self._measure_flat(t, *inputs[1:]))

    def _measure(self, t: float, *inputs: float) -> Measurement:
        return Measurement.from_flat(t, self._measure_flat(t, *inputs))

    def _measure_flat(
        self,
        t: float,
        gx: float,
        gy: float,
        gz: float,
        fx: float,
        fy: float,
        fz: float,
        px: float,
        py: float,
        pz: float,
        vx: float,
        vy: float,
        vz: float,
        qw: float,
        qx: float,
        qy: float,
        qz: float,
    ) -> list[float]:
        if not -math.inf < t < math.inf:
            raise SensorError(f"t_s must be finite, got {t}")
        last = self._last_t
        if last is not None and t < last:
            raise SensorError(f"t_s went backwards: {t} after {last}")
        elapsed = 0.0 if last is None else t - last
        self._last_t = t
        root = math.sqrt(elapsed)

        i = self._i
        if i >= NOISE_BLOCK_SAMPLES:
            # pre-scaled by each figure, so a sample only adds; each stream draws its own
            # block, side by side in one row per sample (one lookup and unpack per sample)
            self._rows = np.hstack(
                [
                    rng.standard_normal((NOISE_BLOCK_SAMPLES, len(scale))) * scale
                    for rng, scale in zip(self._streams, self._scales, strict=True)
                ]
            ).tolist()
            i = 0
        self._i = i + 1
        (
            n0, n1, n2, n3, n4, n5,
            a0, a1, a2, a3, a4, a5,
            p0, p1, p2,
            v0, v1, v2,
            dx, dy, dz,
        ) = self._rows[i]  # fmt: skip

        bx, by, bz = self._gyro_bias
        bx, by, bz = bx + root * n0, by + root * n1, bz + root * n2
        self._gyro_bias = (bx, by, bz)
        gx, gy, gz = gx + bx + n3, gy + by + n4, gz + bz + n5

        bx, by, bz = self._accel_bias
        bx, by, bz = bx + root * a0, by + root * a1, bz + root * a2
        self._accel_bias = (bx, by, bz)
        fx, fy, fz = fx + bx + a3, fy + by + a4, fz + bz + a5

        px, py, pz = px + p0, py + p1, pz + p2
        vx, vy, vz = vx + v0, vy + v1, vz + v2

        if self._attitude_noise:
            # (dx, dy, dz) is half the small rotation vector e
            if self._attitude_exact:
                # exact exponential map for large figures
                half = math.sqrt(dx * dx + dy * dy + dz * dz)
                dw = math.cos(half)
                scale = math.sin(half) / half if half > 0.0 else 1.0
                dx, dy, dz = scale * dx, scale * dy, scale * dz
            else:
                # dq = (1, e/2) for a rotation vector e of a few mrad, renormalised below
                # (the neglected terms are below 1e-8 rad)
                dw = 1.0
            # q (x) dq: a small rotation about body axes
            qw, qx, qy, qz = (
                qw * dw - qx * dx - qy * dy - qz * dz,
                qx * dw + qw * dx + qy * dz - qz * dy,
                qy * dw - qx * dz + qw * dy + qz * dx,
                qz * dw + qx * dy - qy * dx + qw * dz,
            )
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not norm > 0.0:
            raise SensorError("state.quat_nwu_flu must be a non-zero quaternion")
        k = 1.0 / norm
        return [gx, gy, gz, fx, fy, fz, px, py, pz, vx, vy, vz, qw * k, qx * k, qy * k, qz * k]

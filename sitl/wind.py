"""Wind at the vehicle: a log-profile mean plus Dryden turbulence (eq 5-7, DESIGN section 4).

Pure core: the state advances only through :meth:`Wind.step`, with the step length as an
input; randomness comes only from the Generator passed in.

Mean wind, eq (6): speed(z) = V0 / k * ln((z + z0) / z0), k = 0.38 (the paper's Karman
constant), V0 the friction velocity, z0 the roughness length, z the height above ground
(clamped at 0). It is horizontal; its heading follows meteorology: ``heading_from_rad`` is the
direction the wind blows FROM, measured clockwise from north (0 = a north wind blowing
towards the south, pi/2 = an east wind blowing towards the west, i.e. along +y NWU).

Turbulence, eq (7) with MIL-F-8785C low-altitude figures (h in feet, clamped to 10..1000 ft):
sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, L_w = h,
L_u = L_v = h / (0.177 + 0.000823 h)^1.2; W20 is the wind speed at 20 ft (15/30/45 kt for
light/moderate/severe). Explicit sigma and L replace these. Spectra (Dryden)::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)                    T = L / V
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2   (H_w alike)

so the autocorrelations are sigma^2 exp(-tau/T) for u and sigma^2 (1 - tau/(2T)) exp(-tau/T)
for v and w. The axes are the mean wind's: u along the horizontal downwind direction given by
the heading (north-going when the heading is pi), v horizontal and to its left, w up (NWU z).
The airspeed of the frozen-turbulence scaling is V = max(|mean wind - vehicle velocity|,
airspeed_floor_m_s), so a hovering vehicle still meets turbulence.

Discretisation: each filter is run in dimensionless time t / T with unit output variance,
and the output is multiplied by sigma. For a step dt the filters are advanced by their exact
discrete equivalents (transition e^{A dt/T} and the discrete noise covariance from the
continuous one, in closed form), so the output standard deviation is sigma and the
autocorrelation is Dryden's for ANY step, and a change of V, L or sigma leaves the state's
statistics stationary. u: x <- a x + sqrt(1 - a^2) n with a = exp(-dt/T). v, w:
x1' = x2, x2' = -x1 - 2 x2 + xi, y = x1 + sqrt(3) x2 (stationary covariance I/4).
The coefficients are recomputed when the airspeed V leaves +-``AIRSPEED_TOLERANCE_REL``
(1 %) of the airspeed they were computed for, so the time scale used is within 1 % of the
exact one (the output variance is exact regardless), and the MIL-F-8785C intensities and scales are recomputed when the
height moves by more than 1 cm or 0.5 % of itself. The white noise is drawn from the
Generator in blocks of ``NOISE_BLOCK_STEPS`` steps.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass

import numpy as np

from sitl.errors import WindConfigError

KARMAN = 0.38
"""The paper's Karman constant k of eq (6)."""
KNOT_M_S = 0.514444
FOOT_M = 0.3048
REFERENCE_HEIGHT_M = 20.0 * FOOT_M
"""MIL-F-8785C's W20 is the wind speed at 20 ft."""
DEFAULT_ROUGHNESS_M = 0.03
"""Roughness length z0 of open flat grassland."""
DEFAULT_AIRSPEED_FLOOR_M_S = 1.0
MIL_HEIGHT_MIN_FT = 10.0
MIL_HEIGHT_MAX_FT = 1000.0
PRESET_W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
AIRSPEED_TOLERANCE_REL = 0.01
"""The filters' coefficients are recomputed when V leaves +-1 % of the V they were made for."""
SERIES_BELOW_TAU = 0.05
HEIGHT_TOLERANCE_M = 0.01
HEIGHT_TOLERANCE_REL = 0.005
NOISE_BLOCK_STEPS = 2048
_NORMALS_PER_STEP = 5
_SQRT3 = math.sqrt(3.0)


def _check(name: str, value: float, lo: float, inclusive: bool = True) -> float:
    value = float(value)
    ok = math.isfinite(value) and (value >= lo if inclusive else value > lo)
    if not ok:
        rel = ">=" if inclusive else ">"
        raise WindConfigError(f"{name} must be finite and {rel} {lo}, got {value}")
    return value


def friction_velocity_for(
    speed_m_s: float, height_m: float = REFERENCE_HEIGHT_M, roughness_m: float = DEFAULT_ROUGHNESS_M
) -> float:
    """Friction velocity V0 (m/s) that makes the log profile blow ``speed_m_s`` at ``height_m``."""
    _check("speed_m_s", speed_m_s, 0.0)
    _check("height_m", height_m, 0.0, inclusive=False)
    _check("roughness_m", roughness_m, 0.0, inclusive=False)
    return speed_m_s * KARMAN / math.log((height_m + roughness_m) / roughness_m)


def mil_f_8785c_low_altitude(
    height_m: float, w20_m_s: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """MIL-F-8785C low-altitude intensities and scales at a height.

    Returns ((sigma_u, sigma_v, sigma_w) m/s, (L_u, L_v, L_w) m); h is clamped to 10..1000 ft.
    """
    h_ft = min(max(height_m / FOOT_M, MIL_HEIGHT_MIN_FT), MIL_HEIGHT_MAX_FT)
    base = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_m_s
    sigma_u = sigma_w / base**0.4
    length_w = h_ft * FOOT_M
    length_u = h_ft / base**1.2 * FOOT_M
    return (sigma_u, sigma_u, sigma_w), (length_u, length_u, length_w)


@dataclass(frozen=True)
class WindConfig:
    """How the wind blows. The default is still air.

    Attributes:
        friction_velocity_m_s: V0 of eq (6), m/s (0: no mean wind).
        roughness_m: z0 of eq (6), m.
        heading_from_rad: direction the wind blows FROM, rad clockwise from north.
        turbulence_w20_m_s: MIL-F-8785C W20 (wind speed at 20 ft) that sets the turbulence
            intensities and scales at the vehicle's height; 0 with no explicit sigma: none.
        sigma_m_s: explicit (sigma_u, sigma_v, sigma_w), m/s; replaces the W20 figures.
        length_m: explicit (L_u, L_v, L_w), m; required with ``sigma_m_s``.
        airspeed_floor_m_s: V_min of the frozen-turbulence airspeed, m/s.
    """

    friction_velocity_m_s: float = 0.0
    roughness_m: float = DEFAULT_ROUGHNESS_M
    heading_from_rad: float = 0.0
    turbulence_w20_m_s: float = 0.0
    sigma_m_s: tuple[float, float, float] | None = None
    length_m: tuple[float, float, float] | None = None
    airspeed_floor_m_s: float = DEFAULT_AIRSPEED_FLOOR_M_S

    def __post_init__(self) -> None:
        _check("friction_velocity_m_s", self.friction_velocity_m_s, 0.0)
        _check("roughness_m", self.roughness_m, 0.0, inclusive=False)
        if not math.isfinite(float(self.heading_from_rad)):
            raise WindConfigError(f"heading_from_rad must be finite, got {self.heading_from_rad}")
        _check("turbulence_w20_m_s", self.turbulence_w20_m_s, 0.0)
        _check("airspeed_floor_m_s", self.airspeed_floor_m_s, 0.0, inclusive=False)
        if (self.sigma_m_s is None) != (self.length_m is None):
            raise WindConfigError("sigma_m_s and length_m must be given together")
        if self.sigma_m_s is not None and self.length_m is not None:
            if len(self.sigma_m_s) != 3 or len(self.length_m) != 3:
                raise WindConfigError("sigma_m_s and length_m must have 3 entries (u, v, w)")
            for axis, s, length in zip("uvw", self.sigma_m_s, self.length_m, strict=True):
                _check(f"sigma_m_s[{axis}]", s, 0.0)
                _check(f"length_m[{axis}]", length, 0.0, inclusive=False)
            object.__setattr__(self, "sigma_m_s", tuple(float(s) for s in self.sigma_m_s))
            object.__setattr__(self, "length_m", tuple(float(v) for v in self.length_m))

    @property
    def turbulent(self) -> bool:
        """True when the configuration has any turbulence."""
        if self.sigma_m_s is not None:
            return any(s > 0.0 for s in self.sigma_m_s)
        return self.turbulence_w20_m_s > 0.0

    @classmethod
    def preset(
        cls,
        name: str,
        mean_speed_m_s: float = 0.0,
        heading_from_rad: float = 0.0,
        reference_height_m: float = REFERENCE_HEIGHT_M,
        roughness_m: float = DEFAULT_ROUGHNESS_M,
    ) -> WindConfig:
        """Turbulence "none", "light", "moderate" or "severe" (W20 = 0/15/30/45 kt).

        The mean wind is separate: ``mean_speed_m_s`` at ``reference_height_m`` (default 20 ft)
        with the log profile through ``roughness_m``; 0 by default.
        """
        key = str(name).strip().lower()
        if key not in PRESET_W20_KT:
            raise WindConfigError(
                f"unknown turbulence preset {name!r}; choose one of {sorted(PRESET_W20_KT)}"
            )
        return cls(
            friction_velocity_m_s=friction_velocity_for(
                mean_speed_m_s, reference_height_m, roughness_m
            ),
            roughness_m=roughness_m,
            heading_from_rad=heading_from_rad,
            turbulence_w20_m_s=PRESET_W20_KT[key] * KNOT_M_S,
        )

    @classmethod
    def from_mean_speed(
        cls,
        speed_m_s: float,
        heading_from_rad: float = 0.0,
        reference_height_m: float = REFERENCE_HEIGHT_M,
        roughness_m: float = DEFAULT_ROUGHNESS_M,
    ) -> WindConfig:
        """A steady log-profile wind of ``speed_m_s`` at ``reference_height_m``, no turbulence."""
        return cls(
            friction_velocity_m_s=friction_velocity_for(speed_m_s, reference_height_m, roughness_m),
            roughness_m=roughness_m,
            heading_from_rad=heading_from_rad,
        )

    def mean_speed_at(self, height_m: float) -> float:
        """Mean wind speed of eq (6) at a height above ground (m; clamped at 0), m/s."""
        z = max(float(height_m), 0.0)
        return (
            self.friction_velocity_m_s
            / KARMAN
            * math.log((z + self.roughness_m) / self.roughness_m)
        )

    def intensities(
        self, height_m: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """((sigma_u, sigma_v, sigma_w) m/s, (L_u, L_v, L_w) m) at a height."""
        if self.sigma_m_s is not None and self.length_m is not None:
            return self.sigma_m_s, self.length_m
        return mil_f_8785c_low_altitude(height_m, self.turbulence_w20_m_s)


def _q11(tau: float) -> float:
    """Integral of s^2 exp(-2 s) over [0, tau]; a series for small tau avoids cancellation."""
    if tau < SERIES_BELOW_TAU:
        # sum over k of (-2)^k tau^(k+3) / (k! (k+3)); 14 terms are exact to rounding here
        total = 0.0
        coef = tau * tau * tau
        for k in range(14):
            total += coef / (k + 3)
            coef *= -2.0 * tau / (k + 1)
        return total
    return (1.0 - math.exp(-2.0 * tau) * (1.0 + 2.0 * tau + 2.0 * tau * tau)) / 4.0


def second_order_coefficients(tau: float) -> tuple[float, ...]:
    """Exact discrete update of the unit-variance v/w Dryden filter for a step tau = dt / T.

    Returns (f11, f12, f21, f22, l11, l21, l22): x <- F x + Lc n with n ~ N(0, I2), where
    F = exp(A tau) and Lc Lc^T = Q the discrete noise covariance, Lc lower triangular.
    Q = P - F P F^T with the stationary covariance P = I/4, written so nothing cancels.
    """
    e = math.exp(-tau)
    e2 = e * e
    f11, f12, f21, f22 = e * (1.0 + tau), e * tau, -e * tau, e * (1.0 - tau)
    q11 = _q11(tau)
    q12 = 0.5 * tau * tau * e2
    q22 = 0.25 * (-math.expm1(-2.0 * tau) + e2 * (2.0 * tau - 2.0 * tau * tau))
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return f11, f12, f21, f22, l11, l21, l22


def _output_gains(sigma: Sequence[float], dx: float, dy: float) -> tuple[float, ...]:
    """Gains from the filter states to the NWU wind for intensities sigma and heading d.

    u is along the downwind direction d, v along z x d (to its left), w up; the
    second-order filters' output is x1 + sqrt(3) x2.
    """
    su, sv, sw = sigma
    return (
        su * dx,
        su * dy,
        -sv * dy,
        -sv * dy * _SQRT3,
        sv * dx,
        sv * dx * _SQRT3,
        sw,
        sw * _SQRT3,
    )


def _filter_coefficients(
    dt_s: float, airspeed_sq: float, length_m: Sequence[float], floor_m_s: float
) -> tuple[tuple[float, ...], float, float]:
    """Exact coefficients for this step and airspeed, and the band of V^2 they stay valid in.

    Returns (coefficients, v2_lo, v2_hi): (a_u, b_u, then the v and w filters' seven each).
    """
    airspeed = math.sqrt(airspeed_sq)
    below = airspeed < floor_m_s
    if below:
        airspeed = floor_m_s
    lu, lv, lw = length_m
    tau_u, tau_v, tau_w = airspeed * dt_s / lu, airspeed * dt_s / lv, airspeed * dt_s / lw
    cv = second_order_coefficients(tau_v)
    cw = cv if tau_w == tau_v else second_order_coefficients(tau_w)
    coef = (math.exp(-tau_u), math.sqrt(-math.expm1(-2.0 * tau_u)), *cv, *cw)
    hi = (airspeed * (1.0 + AIRSPEED_TOLERANCE_REL)) ** 2
    # below the floor V is the floor whatever the vehicle does
    lo = -1.0 if below else (airspeed * (1.0 - AIRSPEED_TOLERANCE_REL)) ** 2
    return coef, lo, hi


class Wind:
    """Wind velocity at the vehicle, advanced step by step (see the module docstring).

    Args:
        config: the wind's configuration.
        rng: the only source of randomness (turbulence noise and its initial state).

    The turbulence state lives in a generator (fast local variables), so a Wind cannot be
    copied or pickled: build one per simulation from its config and a Generator.
    """

    def __init__(self, config: WindConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        h = config.heading_from_rad
        self._dx, self._dy = -math.cos(h), math.sin(h)  # downwind unit vector, NWU
        self._last = (0.0, 0.0, 0.0)
        # stationary start: unit variance for u, covariance I/4 for the v and w states
        if config.turbulent:
            n = rng.standard_normal(_NORMALS_PER_STEP).tolist()
            start = (n[0], 0.5 * n[1], 0.5 * n[2], 0.5 * n[3], 0.5 * n[4])
        else:
            start = (0.0, 0.0, 0.0, 0.0, 0.0)
        engine = self._engine(start)
        next(engine)
        self._send = engine.send

    @property
    def wind_nwu_m_s(self) -> np.ndarray:
        """The wind returned by the last step, NWU m/s."""
        return np.array(self._last)

    def mean_nwu_m_s(self, pos_nwu_m: Sequence[float]) -> np.ndarray:
        """The mean (log-profile) wind at a position, NWU m/s."""
        speed = self.config.mean_speed_at(float(pos_nwu_m[2]))
        return np.array([speed * self._dx, speed * self._dy, 0.0])

    def step(
        self,
        dt_s: float,
        pos_nwu_m: np.ndarray,
        vel_nwu_m_s: np.ndarray,
        quat_nwu_flu: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance the turbulence by ``dt_s`` and return the wind at the vehicle, NWU m/s.

        The turbulence axes are the mean wind's (MIL-F-8785C low altitude), so the attitude
        ``quat_nwu_flu`` does not enter; it is accepted for the plant's contract.
        """
        pos = np.asarray(pos_nwu_m, dtype=float).reshape(3)
        vel = np.asarray(vel_nwu_m_s, dtype=float).reshape(3)
        return np.array(self.step_floats(dt_s, pos[2], vel[0], vel[1], vel[2]))

    def step_floats(
        self, dt_s: float, height_m: float, vx_m_s: float, vy_m_s: float, vz_m_s: float
    ) -> tuple[float, float, float]:
        """:meth:`step` on plain floats: returns (x, y, z) NWU m/s.

        Only the height (NWU z) and the velocity enter: the mean wind does not vary
        horizontally and the turbulence is frozen-field in the mean wind's axes.
        """
        values = (dt_s, height_m, vx_m_s, vy_m_s, vz_m_s)
        if not (0.0 < dt_s < math.inf and all(-math.inf < v < math.inf for v in values[1:])):
            raise WindConfigError(f"dt_s must be finite and > 0, the state finite; got {values}")
        return self._send(values)

    def unchecked_step(self, values: tuple[float, float, float, float, float]) -> tuple[float, ...]:
        """:meth:`step_floats` on a tuple (dt_s, height_m, vx, vy, vz) already known valid.

        The plant's hot loop calls this with its own fixed step; a bad value here would
        corrupt the wind's state, so everything else should call :meth:`step_floats`.
        """
        return self._send(values)

    def _engine(
        self, start: tuple[float, float, float, float, float]
    ) -> Generator[tuple[float, float, float], tuple[float, float, float, float, float], None]:
        """The wind's state machine: a generator so its state lives in fast local variables.

        Receives (dt_s, height_m, vx, vy, vz), yields the wind (x, y, z) NWU m/s.
        """
        config = self.config
        rng = self._rng
        turbulent = config.turbulent
        explicit = config.sigma_m_s is not None
        w20 = config.turbulence_w20_m_s
        v0k = config.friction_velocity_m_s / KARMAN
        z0 = config.roughness_m
        floor = config.airspeed_floor_m_s
        dx, dy = self._dx, self._dy
        sigma, length = config.intensities(0.0)
        xu, v1, v2, w1, w2 = start
        rows: list[list[float]] = []
        k = n_rows = 0
        coef: tuple[float, ...] = ()
        gain: tuple[float, ...] = ()
        dt_key = -1.0
        v2_lo, v2_hi = math.inf, -math.inf
        z_scales, z_tol = 0.0, -1.0  # forces the first step to compute the scales
        out = self._last
        while True:
            dt_s, z, vx, vy, vz = yield out
            if z < 0.0:
                z = 0.0
            speed = v0k * math.log((z + z0) / z0)
            mx = speed * dx
            my = speed * dy
            if not turbulent:
                out = self._last = (mx, my, 0.0)
                continue
            dz = z - z_scales
            if dz > z_tol or dz < -z_tol:
                if not explicit:
                    sigma, length = mil_f_8785c_low_altitude(z, w20)
                z_scales = z
                z_tol = max(HEIGHT_TOLERANCE_M, HEIGHT_TOLERANCE_REL * z)
                gain = _output_gains(sigma, dx, dy)
                dt_key = -1.0  # the length scales changed: recompute the coefficients
            ax = mx - vx
            ay = my - vy
            airspeed_sq = ax * ax + ay * ay + vz * vz
            if dt_s != dt_key or not v2_lo <= airspeed_sq < v2_hi:
                coef, v2_lo, v2_hi = _filter_coefficients(dt_s, airspeed_sq, length, floor)
                dt_key = dt_s
            if k >= n_rows:
                rows = rng.standard_normal((NOISE_BLOCK_STEPS, _NORMALS_PER_STEP)).tolist()
                n_rows = NOISE_BLOCK_STEPS
                k = 0
            n0, n1, n2, n3, n4 = rows[k]
            k += 1
            au, bu, f11, f12, f21, f22, l11, l21, l22, g11, g12, g21, g22, m11, m21, m22 = coef
            xu = au * xu + bu * n0
            v1, v2 = f11 * v1 + f12 * v2 + l11 * n1, f21 * v1 + f22 * v2 + l21 * n1 + l22 * n2
            w1, w2 = g11 * w1 + g12 * w2 + m11 * n3, g21 * w1 + g22 * w2 + m21 * n3 + m22 * n4
            cux, cuy, cvx, cvx3, cvy, cvy3, cw, cw3 = gain
            out = self._last = (
                mx + cux * xu + cvx * v1 + cvx3 * v2,
                my + cuy * xu + cvy * v1 + cvy3 * v2,
                cw * w1 + cw3 * w2,
            )

"""Thrust-curve fits from a sweep: pure least squares on numbers.

Per motor, from the step means of a sweep (rising and falling steps):

- a curved model: one thrust level per step PWM, linearly interpolated between the steps
  (the vehicle file's own form), so any shape of curve is followed (a quadratic in PWM misses
  the S-shaped curves of real propellers by up to 5 % at the low end); fitted jointly with a
  branch term ``d (e0 + e1 s + e2 s^2)`` (``s = (PWM - 1500 us) / 500 us``, ``d`` = -1
  rising, +1 falling) that absorbs what is left of the sensors' hysteresis and creep; the
  thrust curve is the model at ``d = 0``. A sweep without enough falling steps has no
  branch term, and each level's standard error is its averaging window's;
- the usable range: from the lowest step with thrust, to where the curve's slope has fallen
  to :data:`FLAT_FRACTION` of its largest (thrust stops rising);
- a straight line over the usable range, with its residual checks (a low Durbin-Watson
  statistic says the line misses the curvature);
- 95 % confidence intervals from the least squares covariance (Student t);
- where rpm was measured, ``F = k2 omega^2`` through the origin, its log-log slope (near 2)
  and a free-intercept check for a tare error; where torque was, the yaw torque ratio
  ``Q = r F`` through the origin;
- ArduPilot's MOT_THST_EXPO / MOT_SPIN_MIN / MOT_SPIN_MAX and PX4's THR_MDL_FAC by their
  closed forms (DESIGN section 6).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import stats

from bench.creep import CreepFit
from bench.errors import CalibrationError

PWM_CENTRE_US = 1500.0
PWM_HALF_SPAN_US = 500.0
FLAT_FRACTION = 0.10
MIN_THRUST_N = 0.05
CONFIDENCE = 0.95
DW_STRUCTURE = 1.0
"""A Durbin-Watson statistic below this flags structure the model misses."""
CURVE_TABLE_STEP_US = 50.0
SMOOTH_MIN_KNOTS = 6
SMOOTH_LAMBDAS = np.concatenate([[0.0], np.logspace(-6, 4, 41)])
"""Penalty weights tried (relative to the design's scale); 0 is the plain table."""
OUTLIER_Z = 3.0
"""A step mean this many of its window's standard deviations from the fit left out of it
(leave-one-out) is down-weighted (see :func:`_smoothed_lstsq`)."""
TURNAROUND_US = 150.0
"""Falling steps this close to the top are left out: there the sensors' hysteresis is
between its branches (neither the rising nor the falling one)."""


@dataclass(frozen=True)
class StepMean:
    """The averaging window of one step: mean thrust (N) and the optional channels."""

    pwm_us: float
    direction: int
    """-1 rising, +1 falling."""
    thrust_n: float
    thrust_se_n: float
    n: int
    rpm: float | None = None
    torque_n_m: float | None = None
    current_a: float | None = None


@dataclass(frozen=True)
class Estimate:
    """A fitted value, its standard error and 95 % interval."""

    value: float
    se: float
    ci95: tuple[float, float]

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"value": self.value, "se": self.se, "ci95": list(self.ci95)}


@dataclass(frozen=True)
class Residuals:
    """Residual checks of a model (N)."""

    rms_n: float
    max_abs_n: float
    max_rel: float
    durbin_watson: float
    structured: bool

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return asdict(self)


@dataclass(frozen=True)
class MotorFit:
    """Everything fitted for one motor."""

    motor: int
    knots_us: np.ndarray
    """The step PWMs of the curved model (us, increasing)."""
    coef: np.ndarray
    """The curved model's thrust level at each knot (N)."""
    cov: np.ndarray
    branch: np.ndarray
    """e0, e1, e2 of the hysteresis branch term (N)."""
    curved_residuals: Residuals
    usable_range_us: tuple[float, float]
    linear_intercept: Estimate
    linear_slope_n_per_us: Estimate
    linear_residuals: Residuals
    curved_params: dict[str, Estimate]
    k2_n_s2: Estimate | None = None
    k2_loglog_slope: Estimate | None = None
    k2_intercept_flag: bool = False
    torque_ratio_m: Estimate | None = None
    ardupilot: dict[str, float] = field(default_factory=dict)
    px4_thr_mdl_fac: float = 0.0
    px4_thr_mdl_fac_raw: float = 0.0
    warnings: tuple[str, ...] = ()
    pwm_range_us: tuple[float, float] = (0.0, 0.0)
    creep: CreepFit | None = None
    """The sensors' creep measured on the sweep's dwell (:func:`bench.sweep_rows.measure_creep`)."""

    def thrust_n(self, pwm_us: float | np.ndarray) -> np.ndarray:
        """Fitted thrust (N) at PWM (us), hysteresis removed (the end levels outside)."""
        return np.interp(np.asarray(pwm_us, dtype=float), self.knots_us, self.coef)

    def thrust_se_n(self, pwm_us: float | np.ndarray) -> np.ndarray:
        """Standard error (N) of :meth:`thrust_n`."""
        rows = _hat_basis(np.atleast_1d(np.asarray(pwm_us, dtype=float)), self.knots_us)
        k = self.knots_us.size
        return np.sqrt(np.einsum("ij,jk,ik->i", rows, self.cov[:k, :k], rows))

    def curve_table(self) -> tuple[np.ndarray, np.ndarray]:
        """PWM (us) and thrust (N) table over the usable range for the vehicle file: every
        knot inside it and a point every :data:`CURVE_TABLE_STEP_US`."""
        lo, hi = self.usable_range_us
        grid = np.arange(
            np.ceil(lo / CURVE_TABLE_STEP_US) * CURVE_TABLE_STEP_US, hi, CURVE_TABLE_STEP_US
        )
        inside = self.knots_us[(self.knots_us > lo) & (self.knots_us < hi)]
        pwm = np.unique(np.concatenate([[lo], grid, inside, [hi]]))
        thrust = self.thrust_n(pwm)
        keep = np.concatenate([[True], np.diff(thrust) > 0])
        return pwm[keep], thrust[keep]


def _s(pwm_us: np.ndarray) -> np.ndarray:
    return (pwm_us - PWM_CENTRE_US) / PWM_HALF_SPAN_US


def _hat_basis(pwm_us: np.ndarray, knots_us: np.ndarray) -> np.ndarray:
    """Rows of linear-interpolation weights: ``thrust = rows @ levels`` (ends clipped)."""
    eye = np.eye(knots_us.size)
    return np.column_stack([np.interp(pwm_us, knots_us, eye[j]) for j in range(knots_us.size)])


def _residuals(res: np.ndarray, y: np.ndarray) -> Residuals:
    rms = float(np.sqrt(np.mean(res**2)))
    denom = float(np.sum(res**2))
    dw = float(np.sum(np.diff(res) ** 2) / denom) if denom > 0 else 2.0
    rel = np.abs(res) / np.maximum(np.abs(y), MIN_THRUST_N)
    return Residuals(
        rms_n=rms,
        max_abs_n=float(np.max(np.abs(res))),
        max_rel=float(np.max(rel)),
        durbin_watson=dw,
        structured=bool(dw < DW_STRUCTURE and res.size >= 6),
    )


def _lstsq(design: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    n, k = design.shape
    if n <= k:
        raise CalibrationError(f"{n} points cannot fit {k} parameters")
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    res = y - design @ coef
    dof = n - k
    sigma2 = float(res @ res) / dof
    cov = sigma2 * np.linalg.pinv(design.T @ design)
    tval = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    return coef, cov, res, tval


def _smoothed_lstsq(
    design: np.ndarray, y: np.ndarray, knots_us: np.ndarray, noise_var: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """:func:`_lstsq` with a penalty ``lam * |third differences of the levels|^2``, ``lam``
    chosen by the unbiased risk estimate ``|res|^2 + 2 noise_var edf`` where the step means'
    noise variance is known (their averaging windows'), else by generalised
    cross-validation.

    The levels of neighbouring steps share their noise: a quadratic (the old model) is
    not penalised at all, a large ``lam`` gives it back and ``lam = 0`` is the plain table.
    GCV estimates the noise from the residuals, which also hold what the branch term leaves
    of the sensors' creep; on some motors it then chose a table that followed the steps'
    noise, kinks of 0.1-0.2 % between 50 us steps, a slope error that changes at every
    knot (the paper quad's yaw turns it into torque errors no parameter absorbs). The
    windows' own variance does not take that structure for noise.

    With it known, a step whose leave-one-out residual ``r / (1 - h)`` is beyond
    :data:`OUTLIER_Z` window deviations is down-weighted (weight ``(Z / z)^2``, its
    influence held at that of a Z-sigma step) and the fit is made once more: one step 3.5
    sigma off bent the table into a kink the risk estimate found cheaper than the residual.
    On ten paper-rig calibrations the curves' error left after the best ``a + b T`` over
    1150-1400 us fell from 0.019 % rms (GCV; up to 0.11 % on a motor) to 0.007 % (0.06 %).
    The covariance is the penalised estimator's (``sigma^2 A A^T``), with ``sigma^2`` from
    the (weighted) residuals over the effective degrees of freedom."""
    n, p = design.shape
    k = knots_us.size
    if k < SMOOTH_MIN_KNOTS:
        return _lstsq(design, y)
    diff = np.diff(np.eye(k), n=3, axis=0)
    penalty = np.zeros((p, p))
    penalty[:k, :k] = diff.T @ diff
    best = _penalised_fit(design, y, penalty, noise_var, np.ones(n))
    if best is None:
        return _lstsq(design, y)
    weights = np.ones(n)
    if noise_var is not None and noise_var > 0:
        _, res, solve, _ = best
        leverage = np.einsum("ij,ji->i", design, solve)
        z = np.abs(res) / np.maximum(1.0 - leverage, 1e-6) / np.sqrt(noise_var)
        weights = np.where(z > OUTLIER_Z, (OUTLIER_Z / np.maximum(z, OUTLIER_Z)) ** 2, 1.0)
        if np.any(weights < 1.0):
            best = _penalised_fit(design, y, penalty, noise_var, weights) or best
    coef, res, solve, edf = best
    dof = n - edf
    cov = float(res @ (weights * res)) / dof * (solve @ solve.T)
    tval = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))
    return coef, cov, res, tval


def _penalised_fit(
    design: np.ndarray,
    y: np.ndarray,
    penalty: np.ndarray,
    noise_var: float | None,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """The weighted penalised fit at the best of :data:`SMOOTH_LAMBDAS` (see
    :func:`_smoothed_lstsq`): coefficients, residuals, the linear map y -> coefficients and
    its effective degrees of freedom; None if every weight leaves fewer than one degree
    of freedom."""
    n = y.size
    wd = design * weights[:, None]
    gram = design.T @ wd
    scale = float(np.trace(gram) / np.trace(penalty))
    best = None
    for lam in scale * SMOOTH_LAMBDAS:
        solve = np.linalg.pinv(gram + lam * penalty) @ wd.T
        coef = solve @ y
        res = y - design @ coef
        edf = float(np.trace(design @ solve))
        if n - edf < 1.0:
            continue
        rss = float(res @ (weights * res))
        # GCV without the windows' noise, the unbiased risk estimate with it
        score = n * rss / (n - edf) ** 2 if noise_var is None else rss + 2.0 * noise_var * edf
        if best is None or score < best[0]:
            best = (score, coef, res, solve, edf)
    return None if best is None else best[1:]


def _estimate(value: float, se: float, tval: float) -> Estimate:
    return Estimate(float(value), float(se), (float(value - tval * se), float(value + tval * se)))


def through_origin(x: np.ndarray, y: np.ndarray) -> Estimate:
    """``y = k x`` by least squares: ``k = sum(x y) / sum(x^2)``, with its SE and 95 % CI."""
    if x.size < 2:
        raise CalibrationError("a through-origin fit needs 2 points")
    k = float(np.sum(x * y) / np.sum(x * x))
    res = y - k * x
    sigma2 = float(res @ res) / (x.size - 1)
    se = float(np.sqrt(sigma2 / np.sum(x * x)))
    return _estimate(k, se, float(stats.t.ppf(0.5 + CONFIDENCE / 2, x.size - 1)))


def measured_k1(ratio_m: list[Estimate], k2_n_s2: list[Estimate]) -> tuple[float, float]:
    """k1 (N m s^2) = mean yaw torque ratio times mean k2, and its standard deviation in
    percent: the fits' standard errors of the two means and the scatter of the per-motor
    products (the standard error of their mean) in quadrature.

    The torque over rpm squared that k1 is carries none of the force sensors' errors (the
    thrust cancels between the ratio and k2), so this is the number the identifier's prior
    on the k1 error takes (:func:`companion.identification.k1_error_prior_std`)."""
    n = len(ratio_m)
    r = np.array([e.value for e in ratio_m])
    k = np.array([e.value for e in k2_n_s2])
    r_se = np.sqrt(np.sum(np.square([e.se for e in ratio_m]))) / n
    k_se = np.sqrt(np.sum(np.square([e.se for e in k2_n_s2]))) / n
    k1 = float(r.mean() * k.mean())
    per_motor = r * k
    scatter = float(per_motor.std(ddof=1) / np.sqrt(n)) / k1 if n > 1 else 0.0
    rel = float(np.sqrt((r_se / r.mean()) ** 2 + (k_se / k.mean()) ** 2 + scatter**2))
    return k1, 100.0 * rel


def closed_form_expo(a: np.ndarray, y: np.ndarray) -> float:
    """Least squares ``e`` of ``y = (1 - e) a + e a^2``: sum((a^2-a)(y-a)) / sum((a^2-a)^2)."""
    basis = a * a - a
    denom = float(np.sum(basis * basis))
    if denom <= 0:
        raise CalibrationError("the thrust model needs commands strictly inside 0..1")
    return float(np.sum(basis * (y - a)) / denom)


def fit_motor(
    motor: int,
    steps: Iterable[StepMean],
    pwm_min_us: float = 1000.0,
    pwm_max_us: float = 2000.0,
    flat_fraction: float = FLAT_FRACTION,
    turnaround_us: float = TURNAROUND_US,
) -> MotorFit:
    """Fit one motor's step means (see the module docstring)."""
    steps = [s for s in steps if np.isfinite(s.thrust_n)]
    rising = [s.pwm_us for s in steps if s.direction < 0]
    if rising:
        top = max(rising)
        steps = [s for s in steps if not (s.direction > 0 and s.pwm_us > top - turnaround_us)]
    if len(steps) < 4:
        raise CalibrationError(f"motor {motor}: {len(steps)} steps, need at least 4")
    pwm = np.array([s.pwm_us for s in steps], dtype=float)
    y = np.array([s.thrust_n for s in steps], dtype=float)
    d = np.array([s.direction for s in steps], dtype=float)
    s = _s(pwm)
    knots = np.unique(pwm)
    k = knots.size
    has_branch = bool((d > 0).sum() >= 3 and (d < 0).sum() >= 3 and len(steps) > k + 3)
    cols = [_hat_basis(pwm, knots)]
    if has_branch:
        cols.append(np.column_stack([d, d * s, d * s**2]))
    design = np.column_stack(cols)
    if has_branch or len(steps) > k:
        se = np.array([st.thrust_se_n for st in steps], dtype=float)
        noise_var = float(np.mean(se**2)) if np.all(se > 0) else None
        coef, cov, res, tval = _smoothed_lstsq(design, y, knots, noise_var)
    else:
        # One step per level: the levels are the step means, their errors the windows'.
        se = np.array([st.thrust_se_n for st in steps], dtype=float)
        coef = design.T @ y
        cov = np.diag((design.T @ se) ** 2)
        res = np.zeros_like(y)
        tval = float(stats.norm.ppf(0.5 + CONFIDENCE / 2))
    branch = coef[k:] if has_branch else np.zeros(3)
    corrected = y - (design[:, k:] @ branch if has_branch else 0.0)
    order = np.argsort(pwm, kind="stable")
    curved_res = _residuals(res[order], y[order])
    warnings: list[str] = []
    levels = coef[:k]

    def curve(p: np.ndarray) -> np.ndarray:
        return np.interp(p, knots, levels)

    # Usable range: lowest step giving thrust, up to where the slope has flattened.
    p_min, p_max = float(pwm.min()), float(pwm.max())
    floor = max(MIN_THRUST_N, 0.02 * float(np.max(corrected)))
    with_thrust = pwm[corrected > floor]
    p_lo = float(with_thrust.min()) if with_thrust.size else p_min
    fine = np.arange(p_lo, p_max + 0.5, 1.0)
    slope = np.gradient(curve(fine), fine)
    peak = float(np.max(slope))
    if peak <= 0:
        raise CalibrationError(f"motor {motor}: thrust does not rise with PWM")
    flat = np.nonzero(slope < flat_fraction * peak)[0]
    after_peak = flat[flat > int(np.argmax(slope))]
    p_hi = float(fine[after_peak[0]]) if after_peak.size else p_max
    if p_hi <= p_lo:
        raise CalibrationError(f"motor {motor}: no usable range ({p_lo}..{p_hi} us)")

    # Straight line over the usable range, on the hysteresis-corrected step means.
    use = (pwm >= p_lo) & (pwm <= p_hi)
    if use.sum() < 3:
        raise CalibrationError(f"motor {motor}: {int(use.sum())} steps in the usable range")
    lin_design = np.column_stack([np.ones(int(use.sum())), pwm[use]])
    lin_coef, lin_cov, lin_res, lin_t = _lstsq(lin_design, corrected[use])
    lo_order = np.argsort(pwm[use], kind="stable")
    lin_residuals = _residuals(lin_res[lo_order], corrected[use][lo_order])
    if lin_residuals.structured:
        warnings.append(
            f"motor {motor}: the straight line misses the curvature "
            f"(Durbin-Watson {lin_residuals.durbin_watson:.2f}); use the curved model"
        )
    if curved_res.structured:
        warnings.append(
            f"motor {motor}: curved-model residuals show structure "
            f"(Durbin-Watson {curved_res.durbin_watson:.2f})"
        )
    names = [f"thrust_{p:.0f}_us_n" for p in knots] + ["e0_n", "e1_n", "e2_n"]
    curved_params = {
        names[i]: _estimate(coef[i], np.sqrt(cov[i, i]), tval) for i in range(coef.size)
    }

    fit_kwargs: dict = {}
    rpm = np.array([np.nan if st.rpm is None else st.rpm for st in steps], dtype=float)
    if np.isfinite(rpm).sum() >= 3:
        ok = np.isfinite(rpm) & (rpm > 0) & (corrected > floor)
        omega = rpm[ok] * 2 * np.pi / 60.0
        x, f = omega**2, corrected[ok]
        fit_kwargs["k2_n_s2"] = through_origin(x, f)
        ll_coef, ll_cov, _, ll_t = _lstsq(
            np.column_stack([np.ones_like(x), np.log(omega)]), np.log(f)
        )
        fit_kwargs["k2_loglog_slope"] = _estimate(ll_coef[1], np.sqrt(ll_cov[1, 1]), ll_t)
        fi_coef, fi_cov, _, _ = _lstsq(np.column_stack([np.ones_like(x), x]), f)
        flag = abs(fi_coef[0]) > 2 * np.sqrt(fi_cov[0, 0]) and abs(fi_coef[0]) > 0.02 * f.max()
        fit_kwargs["k2_intercept_flag"] = bool(flag)
        if flag:
            warnings.append(
                f"motor {motor}: F vs omega^2 has an intercept of {fi_coef[0]:.3f} N: tare error?"
            )
        slope_ll = fit_kwargs["k2_loglog_slope"].value
        if abs(slope_ll - 2.0) > 0.2:
            warnings.append(f"motor {motor}: log F vs log omega slope {slope_ll:.2f}, expected 2")
    torque = np.array(
        [np.nan if st.torque_n_m is None else st.torque_n_m for st in steps], dtype=float
    )
    if np.isfinite(torque).sum() >= 3:
        ok = np.isfinite(torque) & (corrected > floor)
        fit_kwargs["torque_ratio_m"] = through_origin(corrected[ok], torque[ok])

    # ArduPilot: t over MOT_PWM_MIN..MAX, a over SPIN_MIN..SPIN_MAX; the thrust fraction
    # runs from 0 at SPIN_MIN to 1 at SPIN_MAX: y = (T - T(lo)) / (T(hi) - T(lo)).
    span = pwm_max_us - pwm_min_us
    spin_min = (p_lo - pwm_min_us) / span
    spin_max = (p_hi - pwm_min_us) / span
    t_lo, t_hi = (float(v) for v in curve(np.array([p_lo, p_hi])))
    a = ((pwm[use] - pwm_min_us) / span - spin_min) / (spin_max - spin_min)
    y_rel = (corrected[use] - t_lo) / (t_hi - t_lo)
    inner = (a > 0) & (a < 1)
    expo_raw = closed_form_expo(a[inner], y_rel[inner]) if inner.sum() >= 2 else 0.0
    expo = float(np.clip(expo_raw, -1.0, 1.0))
    if expo != expo_raw:
        warnings.append(f"motor {motor}: MOT_THST_EXPO {expo_raw:.3f} clipped to {expo:.2f}")
    # PX4: the same closed form with PWM_MIN..PWM_MAX set to the usable range; PX4 takes
    # 0..1 only (a concave curve gives a negative factor).
    fac_raw = expo_raw
    fac = float(np.clip(fac_raw, 0.0, 1.0))
    if fac != fac_raw:
        warnings.append(
            f"motor {motor}: THR_MDL_FAC {fac_raw:.3f} is outside PX4's 0..1 "
            f"(thrust is {'concave' if fac_raw < 0 else 'too convex'} in PWM); {fac:.2f} used"
        )
    return MotorFit(
        motor=motor,
        knots_us=knots,
        coef=levels.copy(),
        cov=cov,
        branch=branch,
        curved_residuals=curved_res,
        usable_range_us=(p_lo, p_hi),
        linear_intercept=_estimate(lin_coef[0], np.sqrt(lin_cov[0, 0]), lin_t),
        linear_slope_n_per_us=_estimate(lin_coef[1], np.sqrt(lin_cov[1, 1]), lin_t),
        linear_residuals=lin_residuals,
        curved_params=curved_params,
        ardupilot={
            "MOT_THST_EXPO": expo,
            "MOT_THST_EXPO_raw": expo_raw,
            "MOT_SPIN_MIN": float(spin_min),
            "MOT_SPIN_MAX": float(spin_max),
        },
        px4_thr_mdl_fac=fac,
        px4_thr_mdl_fac_raw=fac_raw,
        warnings=tuple(warnings),
        pwm_range_us=(p_min, p_max),
        **fit_kwargs,
    )

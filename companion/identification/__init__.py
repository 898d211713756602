"""On-line identification of mass and inertia tensor: recursive least squares, eq (15)-(19),
with the actuation errors a bench leaves in the vehicle file identified beside them.

Phi = (Ix, Ixy, Ixz, Iy, Iyz, Iz, M), the inertia entries as printed in the matrix (body FLU,
about the CoM; the off-diagonals of the paper's vehicle are negative).

Regression (eq 15, U = Gamma Phi, DESIGN section 3), from the applied (saturated) command and
the measured state, body FLU / inertial NWU:

- rotation, three rows linear in the six inertia entries and the actuation parameters below:
  U_rot - Omega x h - dh/dt = I dOmega + Omega x (I Omega) + (actuation terms), h the rotors'
  momentum from the modelled rotor speeds (the reaction dh/dt to the rotors' acceleration is
  on by default; eq (1) leaves it out, a real airframe feels it);
- translation, three rows in M: G(eta) U0 - F_res = M (dv + g e_z), F_res of eq (8) on the
  nominal drag coefficients and the ground velocity (the wind is unknown).

The applied wrench is the nominal allocation (eq 2) of the rotor speeds along the modelled
motor lag, each speed first limited to what its motor can reach: the allocation's limits and
the ends of the motor's nominal thrust curve (a weaker motor tops out below omega_max, and a
command beyond the curve's end gives no more thrust).

Actuation parameters (``ACTUATION_NAMES``). The paper's seven parameters cannot absorb what
a bench leaves wrong on a real quadcopter. A real propeller's yaw torque per newton of thrust,
k1/k2, is 0.01-0.03 m (the paper's k1, k2 give 5 m), so a yaw command is a differential
thrust about 15 times what the same roll torque needs on a 0.2 m arm. A motor whose thrust is
off by e turns that differential into a roll/pitch torque e k2 r_i x (omega_i^2 - mean),
which an Ixz, Iyz explains almost as well; a mean thrust error or a CoM offset adds a torque
proportional to the thrust, which leaks into the inertia through the columns with a non-zero
mean (p^2, q^2, r^2, products); a k1 error scales the yaw torque. Fitted as inertia, on a
1.4 kg airframe (k1/k2 0.015 m, 30 s from take-off, still air): curves off by 0.4 % on one
motor biased the principal moments 4.8 % (tensor norm 5.1 %, products 370 %), k1 5 % low
4.7 %, a bench file's curves (0.7-2.5 % low) and k1 (5 % low) 6.7 % (products 670 %). So the
rotation rows also identify, with their columns filtered alike:

- the CoM's offset (x, y, body FLU, m) from the point the nominal motor positions are
  measured from: the torque -c x (0, 0, U0). Its z is not observable (the thrust has no
  moment arm along z);
- a yaw torque per newton of thrust (m), the yaw part of a thrust mismatch;
- the relative error of the nominal k1 (the yaw torque's scale);
- each motor's relative thrust error about the motors' mean (three parameters, motor 4's is
  minus their sum), acting on the motor's share of the torque commands, omega_i^2 about the
  mean. They are seen only through the products of inertia (above), so one figure-eight
  trades them against the products; a prior (``thrust_error_prior_std``, 0.5 %, the spread
  a bench fit leaves between motors) is kept through the forgetting.

With them the cases above identify to 0.06-0.12 % (principal) and the bench file's to 1.7 %,
about its mean curve error (1.6 %): a thrust error common to all motors, c T = M (a + g) and
c U_rot = Gamma I, is not separable from the mass and the inertia (only the rotors' reaction
torque, known through their inertia, would tell, and it is far too small). It scales M and I
alike, which the law does not mind (it flies on M and I against the same believed thrust),
but the identified values carry it. A CoM offset of the nominal geometry is identified to
a few hundredths of a millimetre, and leaves the inertia unbiased once the rotation rows
wait for the lag model (below): the allocation about the wrong point makes the belief's
first commands differ from the rotors' speeds motor by motor, a roll/pitch transient that
the first window took for inertia (8 mm on the x450 and x650 from hover: 0.7-1.4 %, now
0.04-0.10 %).

Both sides go through the same critically damped second-order low-pass filter
H(s) = wf^2 / (s + wf)^2, so derivatives of measured rates and velocities are never taken
raw: the filtered derivative s H(s) comes out of the filter's state. The equations are linear
in Phi, so filtering both sides alike leaves Phi unchanged. The filter starts from rest with
the rates, the rotor momentum and the velocity taken relative to their values at the start,
so the filtered equations hold from the first sample on (the rotor momentum a hovering
vehicle already had, taken whole, was a reaction-torque impulse at the start: Iz 0.54 % off
on an x650 seed). The rotation rows start later, their channels from rest again then: when
the lag model, which starts at the first command as if the rotors were there, has reached
the rotors' speeds (``rotation_lag_settle_taus``), and not before the law's first moments on
the unidentified belief are over (``rotation_start_s``; see both settings).

RLS, eq (16)-(18) with forgetting lambda and P0 = p0 * E (eq 19; the paper's lambda = 0.95
and P0 = 1e5 E are the defaults, but for the mass block, which forgets nothing by default:
:data:`~companion.identification.config.MASS_FORGETTING` says why). Rows of the two blocks share no parameter, so P stays block
diagonal and is kept as a rotation block (the inertia and the actuation parameters) and a
scalar mass block (the 7x7 matrix of Phi is assembled on request). The RLS step runs every ``update_period_s`` on the filtered regression
(the filter is the anti-aliasing for that decimation); the forgetting factor is per RLS step.

Guards (DESIGN section 3 names the hazards):

- covariance wind-up without excitation: a block is updated, and forgets, only when its
  regressor's energy exceeds a dead-zone (``min_excitation_*``; for the rotation block the
  inertia's columns: the thrust's are excited by gravity alone); trace(P) of each block is
  bounded by its initial value;
- noisy derivatives: the filter above;
- non-physical estimates: M <= 0 or outside a plausible band around the nominal, an inertia
  that is not positive definite or violates the triangle inequality of its principal moments,
  a CoM offset beyond a quarter of the shortest arm or a k1 outside a band are rejected:
  the identifier keeps the last good estimate and drops the rejected
  iteration's data with it (its information too: keeping that, as if the data had said the
  last good estimate, pinned the estimate there; the early, poorly excited windows of some
  seeds were rejected and left a bias of +1.5 % on every principal moment a figure-eight
  later);
- divergence: NaN/inf in Phi or P, or a run of rejected estimates, sets ``healthy = False``
  and freezes the identifier; the controller flies on its last good belief.

The package, one concept per module: :mod:`~companion.identification.regressors` (Phi, the
regressors of eq (15) and the physical test of an inertia),
:mod:`~companion.identification.rls` (eq (16)-(18)),
:mod:`~companion.identification.filter` (the regression filter H(s)),
:mod:`~companion.identification.applied` (the period's applied wrench along the motor lag),
:mod:`~companion.identification.regression` (the per-period sample of eq (15), filtered, and
the rows' starts), :mod:`~companion.identification.window` (the window's normal equations),
:mod:`~companion.identification.config` (:class:`IdentifierConfig`, :class:`IdentificationError`)
and :mod:`~companion.identification.identifier` (:class:`Identifier`, the RLS iterations, the
running mass, the guards and the estimate); the public names are importable from
``companion.identification``.
"""

from companion.identification.config import (
    MASS_FORGETTING,
    PAPER_FORGETTING,
    PAPER_P0,
    WARMUP_LAG_TAUS,
    IdentificationError,
    IdentifierConfig,
    k1_error_prior_std,
    mass_forgetting,
)
from companion.identification.filter import RegressionFilter
from companion.identification.identifier import Identifier
from companion.identification.regression import ROTATION_SETTLE_FILTER_TAUS
from companion.identification.regressors import (
    ACTUATION_NAMES,
    PARAMETER_NAMES,
    inertia_from_phi,
    is_physical_inertia,
    phi_from_parameters,
    rotation_regressor,
    rotation_rows,
    translation_regressor,
)
from companion.identification.rls import RecursiveLeastSquares

__all__ = [
    "ACTUATION_NAMES",
    "MASS_FORGETTING",
    "PAPER_FORGETTING",
    "PAPER_P0",
    "PARAMETER_NAMES",
    "ROTATION_SETTLE_FILTER_TAUS",
    "WARMUP_LAG_TAUS",
    "IdentificationError",
    "Identifier",
    "IdentifierConfig",
    "RecursiveLeastSquares",
    "RegressionFilter",
    "inertia_from_phi",
    "is_physical_inertia",
    "k1_error_prior_std",
    "mass_forgetting",
    "phi_from_parameters",
    "rotation_regressor",
    "rotation_rows",
    "translation_regressor",
]

"""The control laws' equations, eq (9)-(14) of the paper as corrected in DESIGN section 3.

One pure function per equation, in plain floats (the laws run them every control period, in a
budget of 50 us, where numpy costs about a microsecond per call on vectors this small). The
controllers of :mod:`companion.controllers.inverse_dynamics` and
:mod:`companion.controllers.state_feedback` are these functions composed; the kinematics of
eq (4) they use are :func:`companion.model.euler_rates` and :func:`companion.model.body_rates`
(and, differentiated, inside :func:`rotation_torque`).

Frames: inertial NWU, body FLU, ZYX Euler angles. A jet is (value, first, second time
derivative).
"""

from __future__ import annotations

import math

from companion.model import Trig, Vec3

Jet = tuple[float, float, float]
"""(value, first time derivative, second time derivative)."""

MIN_VERTICAL_FORCE_N = 1e-3
"""The least vertical force eq (10) divides by: the law never asks the rotors to pull down."""
MAX_TILT_RAD = 1.2
"""The tilt the outer loop may ask for, and where U0's 1/(cos phi cos theta) is capped."""
_TAN_MAX_TILT = math.tan(MAX_TILT_RAD)
_COS_MAX_TILT = math.cos(MAX_TILT_RAD)
_PI = math.pi
_TWO_PI = 2.0 * math.pi


def desired_acceleration(
    pos_nwu_m: Vec3,
    vel_nwu_m_s: Vec3,
    ref_pos_nwu_m: Vec3,
    ref_vel_nwu_m_s: Vec3,
    ref_acc_nwu_m_s2: Vec3,
    c1: Vec3,
    c2: Vec3,
) -> Vec3:
    """ddX* = ddX_tr - C1 (X - X_tr) - C2 (dX - dX_tr), eq (9), C1 and C2 diagonal."""
    px, py, pz = pos_nwu_m
    vx, vy, vz = vel_nwu_m_s
    rx, ry, rz = ref_pos_nwu_m
    rvx, rvy, rvz = ref_vel_nwu_m_s
    rax, ray, raz = ref_acc_nwu_m_s2
    return (
        rax - c1[0] * (px - rx) - c2[0] * (vx - rvx),
        ray - c1[1] * (py - ry) - c2[1] * (vy - rvy),
        raz - c1[2] * (pz - rz) - c2[2] * (vz - rvz),
    )


def rotor_force(mass_kg: float, acc_nwu_m_s2: Vec3, drag_nwu_n: Vec3, gravity_m_s2: float) -> Vec3:
    """A = M ddX* + F_res + (0, 0, M g), the force the rotors must give (NWU, N): the
    numerators and the denominator of eq (10), with F_res of eq (8).

    Within what the outer loop may ask for: the vertical part at least
    :data:`MIN_VERTICAL_FORCE_N` and the horizontal part within :data:`MAX_TILT_RAD` of the
    vertical (its direction kept).
    """
    ax, ay, az = acc_nwu_m_s2
    fx, fy, fz = drag_nwu_n
    ax, ay, az = mass_kg * ax + fx, mass_kg * ay + fy, mass_kg * az + fz + mass_kg * gravity_m_s2
    if az < MIN_VERTICAL_FORCE_N:
        az = MIN_VERTICAL_FORCE_N
    horiz = math.hypot(ax, ay)
    max_h = az * _TAN_MAX_TILT
    if horiz > max_h:
        ax, ay = ax * max_h / horiz, ay * max_h / horiz
    return ax, ay, az


def desired_tilt(force_nwu_n: Vec3, psi_rad: float) -> tuple[float, float]:
    """(phi~, theta~) of eq (10, corrected) for the rotor force A and the heading psi:

        theta~ = atan((Ax cos psi + Ay sin psi) / Az)
        phi~   = atan((Ax sin psi - Ay cos psi) cos theta~ / Az)

    The values of :func:`desired_tilt_jets` without the derivatives (the state feedback's
    attitude target); a test pins the two equal.
    """
    ax, ay, az = force_nwu_n
    if az < MIN_VERTICAL_FORCE_N:
        az = MIN_VERTICAL_FORCE_N
    cp, sp = math.cos(psi_rad), math.sin(psi_rad)
    theta = math.atan((ax * cp + ay * sp) / az)
    return math.atan((ax * sp - ay * cp) * math.cos(theta) / az), theta


def desired_tilt_jets(force: Vec3, dforce: Vec3, ddforce: Vec3, psi: Jet) -> tuple[Jet, Jet]:
    """(phi~, theta~) of eq (10, corrected) and their first two time derivatives.

    ``force`` is A (NWU, N) with its derivatives (from the reference's jerk and snap,
    M jerk and M snap); ``psi`` is (psi, dpsi, ddpsi). The derivatives are propagated
    exactly through the two arctangents with second-order Taylor jets (products, quotients
    and atan of jets written out in plain floats).
    """
    p0, p1, p2 = psi
    cp, sp = math.cos(p0), math.sin(p0)
    c0, c1, c2 = cp, -sp * p1, -cp * p1**2 - sp * p2
    s0, s1, s2 = sp, cp * p1, -sp * p1**2 + cp * p2
    x0, x1, x2 = force[0], dforce[0], ddforce[0]
    y0, y1, y2 = force[1], dforce[1], ddforce[1]
    z0, z1, z2 = max(force[2], MIN_VERTICAL_FORCE_N), dforce[2], ddforce[2]
    # num_t = ax c + ay s, num_f0 = ax s - ay c
    n0 = x0 * c0 + y0 * s0
    n1 = (x1 * c0 + x0 * c1) + (y1 * s0 + y0 * s1)
    n2 = (x2 * c0 + 2.0 * x1 * c1 + x0 * c2) + (y2 * s0 + 2.0 * y1 * s1 + y0 * s2)
    f0 = x0 * s0 - y0 * c0
    f1 = (x1 * s0 + x0 * s1) - (y1 * c0 + y0 * c1)
    f2 = (x2 * s0 + 2.0 * x1 * s1 + x0 * s2) - (y2 * c0 + 2.0 * y1 * c1 + y0 * c2)
    # theta = atan(num_t / az)
    q = n0 / z0
    dq = (n1 - q * z1) / z0
    ddq = (n2 - 2.0 * dq * z1 - q * z2) / z0
    d = 1.0 / (1.0 + q * q)
    t0, t1, t2 = math.atan(q), dq * d, ddq * d - 2.0 * q * dq * dq * d * d
    ct = math.cos(t0)
    st = math.sin(t0)
    k0, k1, k2 = ct, -st * t1, -ct * t1**2 - st * t2
    # phi = atan(num_f0 cos(theta) / az)
    m0, m1, m2 = f0 * k0, f1 * k0 + f0 * k1, f2 * k0 + 2.0 * f1 * k1 + f0 * k2
    q = m0 / z0
    dq = (m1 - q * z1) / z0
    ddq = (m2 - 2.0 * dq * z1 - q * z2) / z0
    d = 1.0 / (1.0 + q * q)
    return (math.atan(q), dq * d, ddq * d - 2.0 * q * dq * dq * d * d), (t0, t1, t2)


def desired_euler_acceleration(
    euler_rad: Vec3,
    euler_rate_rad_s: Vec3,
    phi_desired: Jet,
    theta_desired: Jet,
    psi_ref: Jet,
    c3: float,
    c4: float,
) -> Vec3:
    """dd(eta)* of eq (11): each angle's desired acceleration (jet's second entry) less
    C3 times its error and C4 times its rate error; the yaw error wrapped to [-pi, pi)."""
    phi, theta, psi = euler_rad
    dphi, dtheta, dpsi = euler_rate_rad_s
    ph0, ph1, ph2 = phi_desired
    th0, th1, th2 = theta_desired
    yaw, dyaw, ddyaw = psi_ref
    return (
        ph2 - c3 * (phi - ph0) - c4 * (dphi - ph1),
        th2 - c3 * (theta - th0) - c4 * (dtheta - th1),
        ddyaw - c3 * ((psi - yaw + _PI) % _TWO_PI - _PI) - c4 * (dpsi - dyaw),
    )


def collective_thrust(vertical_force_n: float, cos_phi: float, cos_theta: float) -> float:
    """U0 = Az / (cos phi cos theta), eq (12) corrected, at the measured attitude; the
    divisor is capped at the cosine of :data:`MAX_TILT_RAD`."""
    tilt_cos = cos_phi * cos_theta
    if tilt_cos < _COS_MAX_TILT:
        tilt_cos = _COS_MAX_TILT
    return vertical_force_n / tilt_cos


def rotation_torque(
    inertia_flat: tuple[float, ...],
    trig: Trig,
    euler_rate_rad_s: Vec3,
    euler_acc_rad_s2: Vec3,
    rate_flu_rad_s: Vec3,
    rotor_momentum_z: float,
) -> Vec3:
    """U_rot = I (Lambda dd(eta) + dLambda/dt d(eta)) + Omega x (I Omega) + Omega x h, eq (13)
    as corrected in DESIGN section 3, with the rotor momentum h = (0, 0, h_z).

    ``inertia_flat`` is I row by row (9 floats); ``trig`` the attitude's (cos phi, sin phi,
    cos theta, sin theta) that Lambda of eq (4) depends on. The inverse dynamics law passes
    the measured Omega and the desired dd(eta)* of eq (11); the state feedback law the
    reference's (without rotor momentum) for its feed-forward.
    """
    cf, sf, ct, st = trig
    dphi, dtheta, dpsi = euler_rate_rad_s
    ddphi, ddtheta, ddpsi = euler_acc_rad_s2
    # dOmega = Lambda dd(eta) + dLambda/dt d(eta)
    a0 = ddphi - st * ddpsi - ct * dtheta * dpsi
    a1 = (
        cf * ddtheta + sf * ct * ddpsi - sf * dphi * dtheta
        + (cf * ct * dphi - sf * st * dtheta) * dpsi
    )  # fmt: skip
    a2 = (
        -sf * ddtheta + cf * ct * ddpsi - cf * dphi * dtheta
        + (-sf * ct * dphi - cf * st * dtheta) * dpsi
    )  # fmt: skip
    i00, i01, i02, i10, i11, i12, i20, i21, i22 = inertia_flat
    p, q, r = rate_flu_rad_s
    lx = i00 * p + i01 * q + i02 * r
    ly = i10 * p + i11 * q + i12 * r
    lz = i20 * p + i21 * q + i22 * r + rotor_momentum_z
    return (
        i00 * a0 + i01 * a1 + i02 * a2 + (q * lz - r * ly),
        i10 * a0 + i11 * a1 + i12 * a2 + (r * lx - p * lz),
        i20 * a0 + i21 * a1 + i22 * a2 + (p * ly - q * lx),
    )


def state_feedback(gain: tuple[tuple[float, ...], ...], error: tuple[float, ...]) -> list[float]:
    """-K (s - s_tr), eq (14) with every entry of the designed gain K (4 x 12; eq 14 keeps
    only the diagonal pairs) on the error (x', y', z, dx', dy', dz, phi, theta, psi, dphi,
    dtheta, dpsi): (U1, U2, U3, U0 - M g) less the feed-forward."""
    e0, e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11 = error
    # the dot products written out: a third of the cost of sum(map(mul, ...)), same sums
    return [
        -(
            k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * e4 + k[5] * e5
            + k[6] * e6 + k[7] * e7 + k[8] * e8 + k[9] * e9 + k[10] * e10 + k[11] * e11
        )
        for k in gain
    ]  # fmt: skip

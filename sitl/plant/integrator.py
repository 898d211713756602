"""The plant's integrator: the fused loop of :meth:`sitl.plant.Plant.step` (the simulator's
hot loop) and the constants it runs on.

One call advances many steps: the plant's state is read into local floats once, the steps
run with the arithmetic written out (no calls per step but the wind's), and the state is
written back once. The scheme is the one :mod:`sitl.plant.plant` describes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sitl.plant.rigid_body import level_at_yaw, rotation_coefficients

if TYPE_CHECKING:
    from sitl.plant.plant import Plant

SMALL_ANGLE_SQ = 1e-4
"""Below this squared rotation per step (10 mrad) the attitude update uses series."""


def step_constants(
    dt: float,
    lag_keep: float,
    g: float,
    mass: float,
    drag: tuple[float, float, float],
    motor_coef: tuple[float, ...],
    principal: tuple[float, ...],
    moments: tuple[float, ...],
) -> tuple[float, ...]:
    """The constants :func:`integrate` unpacks, in its order: the step dt (s), the motor
    lag's keep factor exp(-dt / tau), gravity (m/s^2), the mass (kg), the drag coefficients
    (N s^2/m^2), :func:`sitl.plant.rotors.motor_coefficients` and the principal axes and
    moments of :func:`sitl.plant.rigid_body.principal_axes`."""
    return (
        dt,
        0.5 * dt,
        dt / 6.0,
        dt * dt / 12.0,
        lag_keep,
        g,
        mass * g,
        1.0 / mass,
        *drag,
        # the coefficients of omega^2 halved: the loop sums a^2 + b^2, not their mean
        # (a power of two, so bit for bit the same products)
        *(0.5 * c for c in motor_coef[:13]),
        *motor_coef[13:],
        *principal,
        *rotation_coefficients(principal, moments, dt),
    )


def integrate(plant: Plant, n_steps: int) -> None:
    """``n_steps`` physics steps with the held motor targets (the simulator's hot loop).

    Plain floats in local variables, no calls but the wind's, the arithmetic written out:
    numpy on 3-vectors and Python function calls cost far more than the maths here.
    """
    (
        dt, h2, _s6, c12, keep, g, weight, m_inv, kx, ky, kz,
        k2,
        cx1, cx2, cx3, cx4,
        cy1, cy2, cy3, cy4,
        cz1, cz2, cz3, cz4,
        ch1, ch2, ch3, ch4,
        cr1, cr2, cr3, cr4,
        P0, P1, P2, P3, P4, P5, P6, P7, P8,
        mu0, mu1, mu2, mv0, mv1, mv2, ms0, ms1, ms2,
        au, av, as_,
        bu, cu, bv, cv, bs, cs,
        third,
    ) = plant._consts  # fmt: skip
    t1, t2, t3, t4 = plant._target
    nkx, nky = -kx, -ky
    sqrt, cos, sin = math.sqrt, math.cos, math.sin
    wind_fast = plant._wind_fast
    wx, wy, wz = plant._wind_v
    wind_every = plant._wind_every
    wind_dt = dt * wind_every
    wind_phase = plant._wind_phase

    a1, a2, a3, a4 = plant._om
    p0, q0, r0 = plant._w
    u0, v0, s0 = plant._wp
    qw, qx, qy, qz = plant._q
    px, py, pz = plant._p
    vx, vy, vz = plant._v
    sfx, sfy, sfz = plant._sf
    t = plant._t
    on_ground = plant._on_ground
    touchdown = -1.0

    for _ in range(n_steps):
        t += dt
        # 1. motors: exact first-order lag towards the held target
        b1 = t1 + (a1 - t1) * keep
        b2 = t2 + (a2 - t2) * keep
        b3 = t3 + (a3 - t3) * keep
        b4 = t4 + (a4 - t4) * keep
        # twice the step's mean omega^2 (the coefficients are halved to match)
        w1 = a1 * a1 + b1 * b1
        w2 = a2 * a2 + b2 * b2
        w3 = a3 * a3 + b3 * b3
        w4 = a4 * a4 + b4 * b4
        thrust = k2 * (w1 + w2 + w3 + w4)
        tx = cx1 * w1 + cx2 * w2 + cx3 * w3 + cx4 * w4
        ty = cy1 * w1 + cy2 * w2 + cy3 * w3 + cy4 * w4
        tz = (
            cz1 * w1
            + cz2 * w2
            + cz3 * w3
            + cz4 * w4
            + cr1 * (b1 - a1)
            + cr2 * (b2 - a2)
            + cr3 * (b3 - a3)
            + cr4 * (b4 - a4)
        )
        hz = ch1 * (a1 + b1) + ch2 * (a2 + b2) + ch3 * (a3 + b3) + ch4 * (a4 + b4)
        a1, a2, a3, a4 = b1, b2, b3, b4

        if wind_phase:
            wind_phase -= 1
        elif wind_fast is not None:
            # the wind for the next wind_every steps, advanced over all of them at once
            wx, wy, wz = wind_fast((wind_dt, pz, vx, vy, vz))
            wind_phase = wind_every - 1

        if on_ground:
            # vertical component of the thrust against the weight; friction holds the rest
            if thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) <= weight:
                sfx, sfy, sfz = 0.0, 0.0, g
                continue
            on_ground = False

        # 2. rotation. Euler's equations by RK4 in the principal axes of inertia
        # (I = P D P^T, a stage costs a third of the full-tensor form); they involve
        # neither attitude nor position, and torque and rotor momentum are held over the
        # step. The principal-axis rates are the integrated copy (converting back and
        # forth every step would drift by the rounding of P).
        # K = dt/2 * dOmega'/dt, the torque and the rotor momentum held over the step
        mu = mu0 * tx + mu1 * ty + mu2 * tz
        mv = mv0 * tx + mv1 * ty + mv2 * tz
        ms = ms0 * tx + ms1 * ty + ms2 * tz
        bhu, chu, bhv, chv, bhs, chs = bu * hz, cu * hz, bv * hz, cv * hz, bs * hz, cs * hz
        ku1 = mu + v0 * (au * s0 + bhu) + chu * s0
        kv1 = mv + s0 * (av * u0 + bhv) + chv * u0
        ks1 = ms + u0 * (as_ * v0 + bhs) + chs * v0
        u, v, s = u0 + ku1, v0 + kv1, s0 + ks1
        ku2 = mu + v * (au * s + bhu) + chu * s
        kv2 = mv + s * (av * u + bhv) + chv * u
        ks2 = ms + u * (as_ * v + bhs) + chs * v
        u, v, s = u0 + ku2, v0 + kv2, s0 + ks2
        ku3 = mu + v * (au * s + bhu) + chu * s
        kv3 = mv + s * (av * u + bhv) + chv * u
        ks3 = ms + u * (as_ * v + bhs) + chs * v
        u, v, s = u0 + (ku3 + ku3), v0 + (kv3 + kv3), s0 + (ks3 + ks3)
        u1 = u0 + third * (ku1 + 2.0 * (ku2 + ku3) + mu + v * (au * s + bhu) + chu * s)
        v1 = v0 + third * (kv1 + 2.0 * (kv2 + kv3) + mv + s * (av * u + bhv) + chv * u)
        s1 = s0 + third * (ks1 + 2.0 * (ks2 + ks3) + ms + u * (as_ * v + bhs) + chs * v)
        u0, v0, s0 = u1, v1, s1
        p1 = P0 * u1 + P1 * v1 + P2 * s1
        q1 = P3 * u1 + P4 * v1 + P5 * s1
        r1 = P6 * u1 + P7 * v1 + P8 * s1
        # attitude: exponential map of the rotation vector dt/2 (W0 + W1) + dt^2/12 (W0 x W1)
        # (Magnus to third order for rates varying linearly over the step)
        ex = h2 * (p0 + p1) + c12 * (q0 * r1 - r0 * q1)
        ey = h2 * (q0 + q1) + c12 * (r0 * p1 - p0 * r1)
        ez = h2 * (r0 + r1) + c12 * (p0 * q1 - q0 * p1)
        p0, q0, r0 = p1, q1, r1
        sq = ex * ex + ey * ey + ez * ez
        if sq < SMALL_ANGLE_SQ:
            # cos(a/2) and sin(a/2)/a by their series: exact to rounding below 10 mrad
            dw = 1.0 - sq * (0.125 - sq / 384.0)
            k = 0.5 - sq * (1.0 / 48.0 - sq / 3840.0)
        else:
            angle = sqrt(sq)
            dw = cos(0.5 * angle)
            k = sin(0.5 * angle) / angle
        dx, dy, dz = k * ex, k * ey, k * ez
        # q1 = q0 (x) dq: the increment is a body-frame rotation
        nw = qw * dw - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * dw + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * dw + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * dw
        # the product of unit quaternions is unit to rounding: one Newton step of
        # 1/sqrt(n) about 1 renormalises it to rounding
        k = 1.5 - 0.5 * (nw * nw + nx * nx + ny * ny + nz * nz)
        nw *= k
        nx *= k
        ny *= k
        nz *= k

        # 3. translation with the mid-step attitude (the mean of the two quaternions; the
        # rotation-matrix formula below is scaled for a non-unit quaternion)
        mw, mx, my, mz = qw + nw, qx + nx, qy + ny, qz + nz
        qw, qx, qy, qz = nw, nx, ny, nz
        k = 2.0 / (mw * mw + mx * mx + my * my + mz * mz)
        # (k * a) * b, as k * a * b evaluates: the same products with 5 fewer multiplications
        kmx, kmy, kmz, kmw = k * mx, k * my, k * mz, k * mw
        xx, yy, zz = kmx * mx, kmy * my, kmz * mz
        xy, xz, yz = kmx * my, kmx * mz, kmy * mz
        xw, yw, zw = kmw * mx, kmw * my, kmw * mz
        r00 = 1.0 - yy - zz
        r01 = xy - zw
        r02 = xz + yw
        r10 = xy + zw
        r11 = 1.0 - xx - zz
        r12 = yz - xw
        r20 = xz - yw
        r21 = yz + xw
        r22 = 1.0 - xx - yy
        ax, ay, az = vx - wx, vy - wy, vz - wz
        # body-frame air-relative velocity R^T (v - wind), drag -k Va |Va| per body axis
        ub = r00 * ax + r10 * ay + r20 * az
        vb = r01 * ax + r11 * ay + r21 * az
        wb = r02 * ax + r12 * ay + r22 * az
        sfx = nkx * ub * (ub if ub > 0.0 else -ub) * m_inv
        sfy = nky * vb * (vb if vb > 0.0 else -vb) * m_inv
        sfz = (thrust - kz * wb * (wb if wb > 0.0 else -wb)) * m_inv
        nvx = vx + dt * (r00 * sfx + r01 * sfy + r02 * sfz)
        nvy = vy + dt * (r10 * sfx + r11 * sfy + r12 * sfz)
        nvz = vz + dt * (r20 * sfx + r21 * sfy + r22 * sfz - g)
        px += h2 * (vx + nvx)
        py += h2 * (vy + nvy)
        pz += h2 * (vz + nvz)
        vx, vy, vz = nvx, nvy, nvz
        if pz <= 0.0 and vz <= 0.0:
            # touchdown: perfectly inelastic, settles level at its yaw
            touchdown = sqrt(vx * vx + vy * vy + vz * vz)
            qw, qx, qy, qz = level_at_yaw([qw, qx, qy, qz])
            pz = vx = vy = vz = 0.0
            p0 = q0 = r0 = u0 = v0 = s0 = 0.0
            sfx, sfy, sfz = 0.0, 0.0, g
            on_ground = True

    plant._om = [a1, a2, a3, a4]
    plant._w = [p0, q0, r0]
    plant._wp = [u0, v0, s0]
    plant._q = [qw, qx, qy, qz]
    plant._p = [px, py, pz]
    plant._v = [vx, vy, vz]
    plant._sf = [sfx, sfy, sfz]
    plant._wind_v = (wx, wy, wz)
    plant._wind_phase = wind_phase
    plant._t = t
    plant._on_ground = on_ground
    if touchdown >= 0.0:
        plant.last_touchdown_speed_m_s = touchdown

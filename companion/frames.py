"""The one place where the paper's frames meet MAVLink's.

Inside the maths everything is in the paper's frames: inertial NWU (x north, y west, z up)
and body FLU (x forward, y left, z up). MAVLink speaks inertial NED and body FRD. Both pairs
are related by the same rotation D = diag(1, -1, -1) (half a turn about x), so every
conversion here is its own inverse; the directional names say which way the data goes.

Quaternions are (w, x, y, z), Hamilton convention, rotating body vectors into the inertial
frame. Euler angles are (roll phi, pitch theta, yaw psi), ZYX order: R = Rz(psi) Ry(theta) Rx(phi).
"""

from __future__ import annotations

import math

import numpy as np

FLIP = np.diag([1.0, -1.0, -1.0])
"""D: the rotation between NED and NWU, and between FRD and FLU."""

_EULER_FLIP = np.array([1.0, -1.0, -1.0])
_QUAT_FLIP = np.array([1.0, 1.0, -1.0, -1.0])


def _flip_vector(vec: np.ndarray) -> np.ndarray:
    return np.asarray(vec, dtype=float) * _EULER_FLIP


def ned_to_nwu(vec_ned: np.ndarray) -> np.ndarray:
    """Inertial vector (position, velocity, acceleration) from NED to NWU."""
    return _flip_vector(vec_ned)


def nwu_to_ned(vec_nwu: np.ndarray) -> np.ndarray:
    """Inertial vector from NWU to NED."""
    return _flip_vector(vec_nwu)


def frd_to_flu(vec_frd: np.ndarray) -> np.ndarray:
    """Body vector (rates, forces, torques, specific force) from FRD to FLU."""
    return _flip_vector(vec_frd)


def flu_to_frd(vec_flu: np.ndarray) -> np.ndarray:
    """Body vector from FLU to FRD."""
    return _flip_vector(vec_flu)


def euler_ned_frd_to_nwu_flu(euler_ned_frd_rad: np.ndarray) -> np.ndarray:
    """MAVLink (roll, pitch, yaw) of FRD in NED to the paper's (phi, theta, psi) of FLU in NWU."""
    return np.asarray(euler_ned_frd_rad, dtype=float) * _EULER_FLIP


def euler_nwu_flu_to_ned_frd(euler_nwu_flu_rad: np.ndarray) -> np.ndarray:
    """The paper's (phi, theta, psi) to MAVLink's (roll, pitch, yaw)."""
    return np.asarray(euler_nwu_flu_rad, dtype=float) * _EULER_FLIP


def quat_ned_frd_to_nwu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude quaternion of FRD in NED to that of FLU in NWU: (w, x, -y, -z)."""
    return np.asarray(q_ned_frd, dtype=float) * _QUAT_FLIP


def quat_nwu_flu_to_ned_frd(q_nwu_flu: np.ndarray) -> np.ndarray:
    """Attitude quaternion of FLU in NWU to that of FRD in NED: (w, x, -y, -z)."""
    return np.asarray(q_nwu_flu, dtype=float) * _QUAT_FLIP


def inertia_frd_to_flu(inertia_frd: np.ndarray) -> np.ndarray:
    """Inertia tensor from FRD to FLU axes: D I D (Ixy, Ixz change sign, Iyz does not)."""
    return FLIP @ np.asarray(inertia_frd, dtype=float) @ FLIP


def inertia_flu_to_frd(inertia_flu: np.ndarray) -> np.ndarray:
    """Inertia tensor from FLU to FRD axes."""
    return FLIP @ np.asarray(inertia_flu, dtype=float) @ FLIP


def rotation_from_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Body-to-inertial rotation matrix for ZYX Euler angles (phi, theta, psi)."""
    phi, theta, psi = euler_rad
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_from_rotation(rot: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) of a body-to-inertial rotation matrix."""
    theta = -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0))
    phi = np.arctan2(rot[2, 1], rot[2, 2])
    psi = np.arctan2(rot[1, 0], rot[0, 0])
    return np.array([phi, theta, psi])


def quat_from_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) for ZYX Euler angles (phi, theta, psi)."""
    phi, theta, psi = (float(v) for v in euler_rad)
    return np.array(unit_quat_from_euler(phi, theta, psi))


def unit_quat_from_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """:func:`quat_from_euler` in plain floats (the control laws' attitude target, every
    control period)."""
    cos, sin = math.cos, math.sin
    hf, ht, hp = 0.5 * phi, 0.5 * theta, 0.5 * psi
    cf, sf = cos(hf), sin(hf)
    ct, st = cos(ht), sin(ht)
    cp, sp = cos(hp), sin(hp)
    return (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )


def euler_from_quat(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) of a quaternion (w, x, y, z); need not be unit."""
    w, x, y, z = (np.asarray(q, dtype=float) / np.linalg.norm(q)).tolist()
    return np.array(euler_from_unit_quat(w, x, y, z))


def euler_from_unit_quat(qw: float, qx: float, qy: float, qz: float) -> list[float]:
    """ZYX Euler angles (phi, theta, psi) of a unit quaternion (w, x, y, z), plain floats.

    :func:`euler_from_quat` without the normalisation and the numpy overhead (for callers
    whose quaternions are unit already, every period).
    """
    s = 2.0 * (qw * qy - qz * qx)
    s = -1.0 if s < -1.0 else (1.0 if s > 1.0 else s)
    return [
        math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy)),
        math.asin(s),
        math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)),
    ]


def rotation_from_quat(q: np.ndarray) -> np.ndarray:
    """Body-to-inertial rotation matrix of a quaternion (w, x, y, z); need not be unit."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )

"""Telemetry decoding: ATTITUDE and LOCAL_POSITION_NED into the paper's frames (pure)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink import mavutil

from companion import frames
from companion.state import VehicleState

mavlink = mavutil.mavlink

MS_PER_S = 1000.0


MAX_SKEW_S = 0.05
"""ATTITUDE and LOCAL_POSITION_NED further apart than this do not make one state."""


def _state_signs() -> np.ndarray | None:
    """The conversions of :mod:`companion.frames` that a state needs, as one sign vector
    over (pos, vel, euler, rate); None if any of them is not an elementwise sign change."""
    ones = np.ones(3)
    signs = np.concatenate(
        [
            frames.ned_to_nwu(ones),
            frames.ned_to_nwu(ones),
            frames.euler_ned_frd_to_nwu_flu(ones),
            frames.frd_to_flu(ones),
        ]
    )
    probe = np.array([0.3, -0.7, 1.1])
    convert = (
        frames.ned_to_nwu,
        frames.ned_to_nwu,
        frames.euler_ned_frd_to_nwu_flu,
        frames.frd_to_flu,
    )
    for k, fn in enumerate(convert):
        if not np.array_equal(fn(probe), probe * signs[3 * k : 3 * k + 3]):
            return None
    return signs


_STATE_SIGNS = _state_signs()


def state_from_fields(attitude: Sequence[float], local_position: Sequence[float]) -> VehicleState:
    """A state from the unpacked ATTITUDE and LOCAL_POSITION_NED fields (wire order:
    time_boot_ms, then roll, pitch, yaw, rollspeed, pitchspeed, yawspeed / x, y, z, vx, vy,
    vz; NED/FRD) in NWU/FLU, at the attitude's time."""
    if _STATE_SIGNS is None:
        return state_from_mavlink(
            int(attitude[0]), attitude[1:4], attitude[4:7], local_position[1:4], local_position[4:7]
        )
    # One array for the four vectors: the frames' sign changes in one multiplication (this
    # runs every control period).
    v = np.array((*local_position[1:7], *attitude[1:7]), dtype=float)
    v *= _STATE_SIGNS
    return VehicleState(attitude[0] / MS_PER_S, v[0:3], v[3:6], v[6:9], v[9:12])


def state_from_mavlink(
    time_boot_ms: int,
    euler_ned_frd_rad: Sequence[float],
    rate_frd_rad_s: Sequence[float],
    pos_ned_m: Sequence[float],
    vel_ned_m_s: Sequence[float],
) -> VehicleState:
    """ATTITUDE and LOCAL_POSITION_NED fields to a :class:`VehicleState` in NWU/FLU."""
    return VehicleState(
        t_s=time_boot_ms / MS_PER_S,
        pos_nwu_m=frames.ned_to_nwu(pos_ned_m),
        vel_nwu_m_s=frames.ned_to_nwu(vel_ned_m_s),
        euler_rad=frames.euler_ned_frd_to_nwu_flu(euler_ned_frd_rad),
        rate_flu_rad_s=frames.frd_to_flu(rate_frd_rad_s),
    )


class TelemetryAssembler:
    """Pairs ATTITUDE with LOCAL_POSITION_NED into fresh states (pure: fields in, state out).

    A state is fresh when both messages arrived since the previous state, both stamped later
    than it and within :data:`MAX_SKEW_S` of each other; its time is the attitude's.
    Non-finite fields are rejected (counted in ``rejected``).
    """

    def __init__(self) -> None:
        # The messages' fields in wire order: (time_boot_ms, three floats, three floats).
        self._attitude: tuple | None = None
        self._position: tuple | None = None
        self._last_ms = -1
        self.rejected = 0
        self.states = 0

    def attitude(
        self,
        time_boot_ms: int,
        euler_ned_frd_rad: Sequence[float],
        rate_frd_rad_s: Sequence[float],
    ) -> VehicleState | None:
        """Feed ATTITUDE; returns a fresh state when this completes one."""
        return self.attitude_fields((int(time_boot_ms), *euler_ned_frd_rad, *rate_frd_rad_s))

    def local_position(
        self, time_boot_ms: int, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float]
    ) -> VehicleState | None:
        """Feed LOCAL_POSITION_NED; returns a fresh state when this completes one."""
        return self.local_position_fields((int(time_boot_ms), *pos_ned_m, *vel_ned_m_s))

    def attitude_fields(self, fields: tuple) -> VehicleState | None:
        """Feed ATTITUDE as its 7 wire-order fields (time_boot_ms first)."""
        if not self._usable(fields):
            return None
        self._attitude = fields
        return self._emit() if self._position is not None else None

    def local_position_fields(self, fields: tuple) -> VehicleState | None:
        """Feed LOCAL_POSITION_NED as its 7 wire-order fields (time_boot_ms first)."""
        if not self._usable(fields):
            return None
        self._position = fields
        return self._emit() if self._attitude is not None else None

    def _usable(self, fields: tuple) -> bool:
        # A sum is finite only when every term is (an overflow to inf is rejected too).
        if fields[0] <= self._last_ms or not math.isfinite(sum(fields)):
            self.rejected += 1
            return False
        return True

    def _emit(self) -> VehicleState | None:
        att = self._attitude
        pos = self._position
        if att is None or pos is None:
            return None
        t_att = att[0]
        t_pos = pos[0]
        if abs(t_att - t_pos) > MAX_SKEW_S * MS_PER_S:
            # Keep the newer half: the older one can never pair with anything fresh.
            if t_att < t_pos:
                self._attitude = None
            else:
                self._position = None
            return None
        self._attitude = None
        self._position = None
        self._last_ms = t_att
        self.states += 1
        return state_from_fields(att, pos)

"""camnet's world frame (ENU) and a vehicle's local frame (MAVLink LOCAL_NED),
in one place.

camnet's world is x east, y north, z up [m], yaw about +z from east [rad].
A MAVLink vehicle reports and takes positions in its local NED frame: x north,
y east, z down, from its own origin (usually its home), yaw about +down from
north. `origin_enu` is where that origin lies in camnet's world; several SITL
vehicles that share one home point share one origin, and each has its own
when each was started at its own home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.runtime.angles import wrap_pi

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LocalFrame:
    """A vehicle's LOCAL_NED frame placed in camnet's ENU world."""

    origin_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_ned(self, p_enu: FloatArray) -> FloatArray:
        """World ENU position [m] -> the vehicle's local NED [m]."""
        d = np.asarray(p_enu, float)[:3] - np.asarray(self.origin_enu, float)
        return np.array([d[1], d[0], -d[2]])

    def to_enu(self, p_ned: FloatArray) -> FloatArray:
        """The vehicle's local NED position [m] -> world ENU [m]."""
        n = np.asarray(p_ned, float)[:3]
        return np.array([n[1], n[0], -n[2]]) + np.asarray(self.origin_enu, float)

    @staticmethod
    def vel_to_enu(v_ned: FloatArray) -> FloatArray:
        v = np.asarray(v_ned, float)[:3]
        return np.array([v[1], v[0], -v[2]])

    @staticmethod
    def yaw_to_ned(yaw_enu: float) -> float:
        """Yaw from east, counter-clockwise [rad] -> heading from north, clockwise."""
        return wrap_pi(math.pi / 2 - yaw_enu)

    @staticmethod
    def yaw_to_enu(yaw_ned: float) -> float:
        return wrap_pi(math.pi / 2 - yaw_ned)

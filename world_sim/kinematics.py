"""Vehicle kinematics integrated by world_sim."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def integrator_step(
    pos_m: FloatArray, waypoint_m: FloatArray, *, max_speed_mps: float, dt_s: float
) -> FloatArray:
    """Single integrator (11) with a speed limit: move straight toward the
    waypoint at most max_speed * dt per step, stopping on it."""
    delta = np.asarray(waypoint_m, float) - pos_m
    dist = float(np.linalg.norm(delta))
    reach = max_speed_mps * dt_s
    if dist <= reach:
        return np.asarray(waypoint_m, float).copy()
    return pos_m + delta * (reach / dist)


def yaw_step(psi_rad: float, target_rad: float, *, max_rate_rps: float, dt_s: float) -> float:
    """Turn toward the target heading the short way round, at most
    max_rate * dt per step; the result is wrapped to (-pi, pi]."""
    delta = math.remainder(target_rad - psi_rad, 2.0 * math.pi)
    reach = max_rate_rps * dt_s
    return math.remainder(psi_rad + max(-reach, min(reach, delta)), 2.0 * math.pi)

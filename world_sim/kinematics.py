"""Vehicle kinematics integrated by world_sim."""

from __future__ import annotations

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
